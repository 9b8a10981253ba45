"""The case registry and the command line's dispatch on it: ``pyotm cases``, ``pyotm run NAME``,
one-line errors for an unknown case or key, and the shared configuration holding only what
every case shares."""

import pytest

from pyotm import cli, config as configuration
from pyotm.cases import case_names, get_case
from pyotm.errors import UserError


def error_lines(capsys) -> list[str]:
    return [line for line in capsys.readouterr().err.splitlines() if line.strip()]


def test_pyotm_cases_lists_every_case_in_one_line_each(capsys):
    assert cli.main(["cases"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(case_names())
    assert "cap" in case_names()
    for line, name in zip(lines, case_names()):
        assert get_case(name).description in line


def test_an_unknown_case_is_one_line_naming_the_known_ones(tmp_path, capsys):
    assert cli.main(["run", "cylinder", "--out", str(tmp_path / "run")]) == 2
    lines = error_lines(capsys)
    assert len(lines) == 1 and lines[0].startswith("pyotm: error: ")
    assert "'cylinder'" in lines[0] and all(name in lines[0] for name in case_names())
    assert not (tmp_path / "run").exists()


def test_a_config_file_naming_an_unknown_case_is_refused(tmp_path, capsys):
    """[case] name = "cylinder" used to be ignored (the cap ran): now it is an error."""
    (tmp_path / "c.toml").write_text('[case]\nname = "cylinder"\n')
    assert cli.main(["run", "cap", "--config", str(tmp_path / "c.toml"),
                     "--out", str(tmp_path / "run")]) == 2
    lines = error_lines(capsys)
    assert len(lines) == 1 and "[case] name = 'cylinder'" in lines[0]
    with pytest.raises(configuration.ParameterError, match="cylinder"):
        configuration.load_toml(tmp_path / "c.toml")


def test_a_config_file_of_the_cap_names_its_case(tmp_path):
    (tmp_path / "c.toml").write_text('[case]\nname = "cap"\n[resolution]\npreset = "tiny"\n')
    c = configuration.load_toml(tmp_path / "c.toml")
    assert c["case"]["name"] == "cap" and c["resolution"]["preset"] == "tiny"
    assert configuration.load_toml(tmp_path / "c.toml", "cap") == c


def test_unknown_keys_and_sections_are_one_line(tmp_path, capsys):
    (tmp_path / "c.toml").write_text('[geometry]\nradius_m = 1.0\n')
    assert cli.main(["run", "cap", "--config", str(tmp_path / "c.toml"),
                     "--out", str(tmp_path / "run")]) == 2
    lines = error_lines(capsys)
    assert len(lines) == 1 and "unknown parameter 'radius_m' in [geometry]" in lines[0]
    with pytest.raises(UserError, match=r"unknown section \[wall\]"):
        configuration.merge(configuration.defaults("cap"), {"wall": {}}, "test")


def test_the_shared_defaults_hold_only_what_every_case_shares():
    assert set(configuration.DEFAULTS) == {"case", "material", "solver", "run"}
    assert configuration.DEFAULTS["run"]["t_end_s"] is None  # every case gives its own
    for name in case_names():
        c = configuration.defaults(name)
        assert c["case"]["name"] == name and c["run"]["t_end_s"] > 0
        assert configuration.validate(c) is c
        for section in configuration.DEFAULTS:
            assert set(c[section]) >= set(configuration.DEFAULTS[section])


def test_the_case_name_cannot_be_changed_by_an_override():
    with pytest.raises(configuration.ParameterError, match=r"\[case\] name = 'nope'"):
        configuration.merge(configuration.defaults("cap"), {"case": {"name": "nope"}}, "test")


# ------------------------------------------------------------------ the observer protocol
class Recorder:
    """An observer that records how the time loop calls it."""

    outputs = ()

    def __init__(self):
        self.calls = []

    def start(self, sim, out, resume_from):
        self.calls.append(("start", resume_from))

    def after_step(self, sim, t_before):
        assert t_before < sim.time
        self.calls.append(("after_step", sim.step_count))

    def close(self):
        self.calls.append(("close",))

    def finish(self, sim, end):
        self.calls.append(("finish", end.status))
        from threadpoolctl import threadpool_info
        return {"recorded_steps": sum(c[0] == "after_step" for c in self.calls),
                "blas_threads": sorted({p["num_threads"] for p in threadpool_info()
                                        if p["user_api"] == "blas"})}


def test_the_time_loop_runs_the_observers_of_a_case(tmp_path):
    """start once (a new run: no resume time), after_step once per step in step order, close,
    then finish with the status; what finish returns is in summary.json."""
    import json

    from pyotm.cases.base import Case, CaseDefinition, register
    from pyotm.discretisation import box_mesh, from_tetrahedra
    from pyotm.material import NeoHookean
    from pyotm.run import run_case
    from pyotm.solver import Problem

    recorder = Recorder()

    def build(config):
        material = NeoHookean(E=200e9, nu=0.3, density=8000.0)
        d = from_tetrahedra(*box_mesh((0.01, 0.01, 0.01), (2, 2, 2)), density=material.density)
        d.nodes.v[:, 0] = 1.0
        return Case(name="recorded_block", problem=Problem(d.nodes, d.material_points, material),
                    observers=[recorder])

    register(CaseDefinition(name="recorded_block", description="a block in free flight (test)",
                            defaults={"run": {"t_end_s": 1e-6}}, validate=lambda c: None,
                            build=build, headline=lambda s: f"{s['recorded_steps']} steps"))
    c = configuration.merge(configuration.defaults("recorded_block"),
                            {"run": {"frames": 1, "threads": 1}}, "test")
    summary = run_case(configuration.validate(c), None, tmp_path / "run", progress=False)
    steps = summary["n_steps"]
    assert steps >= 2
    assert recorder.calls == [("start", None), *(("after_step", k) for k in range(1, steps + 1)),
                              ("close",), ("finish", "finished")]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["recorded_steps"] == steps
    assert summary["blas_threads"] == [1]  # the run limits numpy's BLAS (_threads.BLAS_THREADS)


def test_the_launch_is_read_from_the_launchers_variables():
    """Open MPI's and Hydra's variables give (size, rank); none, or nonsense, one rank (a run on
    several ranks: tests/test_distributed.py)."""
    from pyotm.launch import launched_ranks

    assert launched_ranks({"OMPI_COMM_WORLD_SIZE": "4", "OMPI_COMM_WORLD_RANK": "3"}) == (4, 3)
    assert launched_ranks({"PMI_SIZE": "2", "PMI_RANK": "1"}) == (2, 1)
    assert launched_ranks({}) == (1, 0) and launched_ranks({"PMI_SIZE": "x"}) == (1, 0)


@pytest.mark.parametrize("v_mid, shown", [(-0.2, "0 m/s"), (-0.0, "0 m/s"), (1786.697, "1787 m/s"),
                                          (None, "n/a")])
def test_the_cap_headline_rounds_the_witness_velocity_without_a_minus_zero(v_mid, shown):
    from pyotm.cases.cap import headline

    text = headline({"v_mid_final_m_per_s": v_mid, "witness_eroded": False, "n_fragments": 1,
                     "eroded_mass_fraction": 0.0})
    assert text.startswith(f"witness velocity {shown},"), text
