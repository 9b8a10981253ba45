"""Fault injection: a `tiny` run killed (SIGKILL) in the middle of a step, of a checkpoint, of a
frame and of its summary, stopped by SIGTERM, sharing its directory with a second pyotm, filling
its disk (a file size limit, always; a small tmpfs where mounting works), and fed generated bad
configurations (hypothesis).

Each kill happens in a child process that runs the real command line with one function wrapped
to SIGKILL itself at the chosen moment; the run is then resumed with ``pyotm run --resume`` and
must end bit for bit where the uninterrupted run ends: checkpoint, CSV series, frames, `.pvd`
and summary (less its wall-clock figures), with no temporary file left behind.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from pyotm import cli, config as configuration
from pyotm.output.checkpoint import load_checkpoint
from pyotm.output.rundir import MANIFEST
from pyotm.output.vtk import read_pvd

#: 12 us, a frame (and a checkpoint) every 2 us: points are discarded from 7.8 us on, so that
#: resumes from 6 us and from 8 us both cover the discarded-energy bookkeeping
RUN = ["run", "cap", "--resolution", "tiny", "--quiet", "--threads", "2", "--t-end", "12",
       "--frames", "6"]
T_END = 12e-6
#: summary entries that measure the machine (or how the process sat on it), not the run
TIMING = ("wall_time_s", "mp_steps_per_s", "phase_seconds", "neighbour_list_builds",
          "neighbour_list_checks", "neighbour_list_partial_builds", "epsilon_list_builds",
          "peak_rss_mb_per_rank", "omp_proc_bind")

#: The child process: the command line with one function wrapped to SIGKILL the process (or to
#: lower the file size limit) at the N-th call.  argv: mode, N, then pyotm's arguments.
CHILD = textwrap.dedent("""
    import os, resource, signal, sys, time
    import numpy
    from pyotm import cli, report, run
    from pyotm.output import vtk
    from pyotm.solver import Simulation

    mode, n, argv = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
    calls = [0]

    def nth():
        calls[0] += 1
        return calls[0] == n

    def die():
        os.kill(os.getpid(), signal.SIGKILL)

    def wrap(owner, name, before=None, after=None):
        real = getattr(owner, name)
        def wrapped(*args, **kwargs):
            if before is not None:
                before(*args)
            result = real(*args, **kwargs)
            if after is not None:
                after(*args)
            return result
        setattr(owner, name, wrapped)

    if mode == "step":        # in step n: the nodes have moved, the material points not yet
        wrap(Simulation, "update_material_points",
             before=lambda sim: die() if sim.step_count == n else None)
    elif mode == "checkpoint":  # checkpoint n: its temporary file is complete, not yet renamed
        wrap(numpy, "savez", after=lambda f, *a: (f.flush(), os.fsync(f.fileno()), die())
             if nth() else None)
    elif mode == "frame":     # frame n: its material points are written and listed, its nodes not
        wrap(vtk, "write_nodes", before=lambda *a: die() if nth() else None)
    elif mode == "summary":   # after the last step, while the summary and the report are written
        wrap(report, "make_report", before=lambda *a: die())
    elif mode == "slow":      # n ms more a step, for signals and a second process to arrive
        wrap(Simulation, "step", before=lambda *a: time.sleep(n / 1000))
    elif mode == "fsize":     # the disk fills after checkpoint n: files may not grow past 300 kB
        limit = lambda *a: resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, resource.RLIM_INFINITY))
        wrap(run, "save_checkpoint", after=lambda *a, **k: limit() if nth() else None)
    sys.exit(cli.main(argv))
""")


def child(mode: str, n: int, argv, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", CHILD, mode, str(n), *argv],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def pyotm(argv, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pyotm.cli", *argv], capture_output=True,
                          text=True, timeout=300, **kwargs)


def error_line(stderr: str) -> str:
    """The one line a failed command prints (and nothing else: no traceback)."""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The uninterrupted run."""
    out = tmp_path_factory.mktemp("reference") / "run"
    result = pyotm([*RUN, "--out", str(out)])
    assert result.returncode == 0, result.stderr
    return out


def files(run: Path) -> set[str]:
    return {p.relative_to(run).as_posix() for p in run.rglob("*") if p.is_file()}


def assert_same_run(reference: Path, run: Path) -> None:
    """``run`` ended bit for bit where ``reference`` did, and left nothing behind."""
    a, b = load_checkpoint(reference / "checkpoint.npz"), load_checkpoint(run / "checkpoint.npz")
    assert a[2:4] == b[2:4]  # time, step
    for name in ("x", "v", "mass", "fixed"):
        assert getattr(a[0], name).tobytes() == getattr(b[0], name).tobytes(), name
    for name in ("x", "F", "stress", "volume", "mass", "failed", "energy_density"):
        assert getattr(a[1], name).tobytes() == getattr(b[1], name).tobytes(), name
    for name in a[1].internal:
        assert a[1].internal[name].tobytes() == b[1].internal[name].tobytes(), name
    outputs = files(reference) - {"run.log", MANIFEST, "summary.json", "checkpoint.npz"}
    assert files(run) == files(reference)  # no temporary file, no second copy of a frame
    for name in sorted(outputs):
        if name.endswith((".csv", ".vtu", ".pvd")):
            assert (reference / name).read_bytes() == (run / name).read_bytes(), name
    assert read_pvd(reference / "cap.pvd") == read_pvd(run / "cap.pvd")
    x, y = (json.loads((d / "summary.json").read_text()) for d in (reference, run))
    for key in TIMING:
        x.pop(key), y.pop(key)
    assert x == y
    recorded = {line for line in (run / MANIFEST).read_text().splitlines()
                if not line.startswith("#")}
    assert files(run) - {MANIFEST} <= recorded  # every file of the run is pyotm's, on record


def resume(run: Path) -> None:
    result = pyotm(["run", "--resume", str(run), "--quiet"])
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize("mode, n", [("step", 70), ("checkpoint", 5), ("frame", 5),
                                     ("summary", 1)])
def test_sigkill_then_resume_gives_the_uninterrupted_run(mode, n, reference, tmp_path):
    run = tmp_path / "run"
    killed = child(mode, n, [*RUN, "--out", str(run)])
    killed.communicate(timeout=300)
    assert killed.returncode == -signal.SIGKILL
    if mode == "checkpoint":  # a temporary file as large as a checkpoint is left ...
        stale = [p for p in run.iterdir() if p.name.startswith(".checkpoint.npz.")]
        assert len(stale) == 1 and stale[0].stat().st_size > 1e6
    resume(run)  # ... and removed by the resume
    assert_same_run(reference, run)


def test_sigterm_stops_after_the_step_with_a_checkpoint(reference, tmp_path):
    """SIGTERM is Ctrl-C: the step in progress ends, the state is checkpointed, one line says
    how to resume, exit status 128 + 15."""
    run = tmp_path / "run"
    process = child("slow", 20, [*RUN, "--out", str(run)])
    rows = wait_for_rows(run / "energies.csv", 30, process)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 128 + signal.SIGTERM
    line = error_line(err)
    assert "stopped by SIGTERM at t = " in line and "checkpoint written" in line
    assert line.endswith(f"resume with: pyotm run --resume {run}")
    _, _, t, step, _ = load_checkpoint(run / "checkpoint.npz")
    assert step >= rows and f"t = {t * 1e6:.3f} µs (step {step})" in line
    assert "stopped by SIGTERM" in (run / "run.log").read_text()
    resume(run)
    assert_same_run(reference, run)


def wait_for_rows(path: Path, rows: int, process: subprocess.Popen) -> int:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        assert process.poll() is None, process.communicate()
        with contextlib.suppress(FileNotFoundError):
            n = path.read_text().count("\n") - 1
            if n >= rows:
                return n
        time.sleep(0.01)
    raise AssertionError(f"{path} has not got {rows} rows")


def test_a_second_pyotm_in_the_same_run_directory_is_refused(reference, tmp_path, capsys):
    """While a run goes on, --resume and --overwrite of its directory are refused in one line
    naming the process, and change nothing: the run ends as if alone."""
    run = tmp_path / "run"
    process = child("slow", 100, [*RUN, "--out", str(run)])  # ~9 s, while the second tries
    wait_for_rows(run / "energies.csv", 5, process)
    for argv in (["run", "--resume", str(run), "--quiet"], [*RUN, "--out", str(run), "--overwrite"]):
        assert cli.main(argv) == 2
        line = error_line(capsys.readouterr().err)
        assert f"in use by another pyotm process (pid {process.pid})" in line
    assert process.wait(timeout=300) == 0
    assert_same_run(reference, run)


def test_disk_full_from_the_start_file_size_limit(tmp_path):
    """`ulimit -f` below the size of a checkpoint: one line, exit 2, the cause in run.log, no
    temporary file, no traceback (SIGXFSZ would kill the process: pyotm ignores it)."""
    run = tmp_path / "run"
    limit = lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (1_000_000, resource.RLIM_INFINITY))  # noqa: E731
    result = pyotm([*RUN, "--out", str(run)], preexec_fn=limit)
    assert result.returncode == 2
    line = error_line(result.stderr)
    assert "checkpoint.npz': File too large (the file size limit, ulimit -f, was reached)" in line
    assert line.split("error: ", 1)[1] in (run / "run.log").read_text()
    assert not [name for name in files(run) if name.endswith(".tmp")]


def test_disk_full_in_the_middle_keeps_the_checkpoint(reference, tmp_path):
    """Files may not grow past 300 kB from the second checkpoint on: the next frame or
    checkpoint fails in one line, exit 2; the second checkpoint is intact and a resume (with
    room again) ends where the uninterrupted run does."""
    run = tmp_path / "run"
    process = child("fsize", 2, [*RUN, "--out", str(run)])
    _, err = process.communicate(timeout=300)
    assert process.returncode == 2
    line = error_line(err)
    assert "File too large" in line or "VTK could not write" in line
    assert line.split("error: ", 1)[1] in (run / "run.log").read_text()
    nodes, mp, t, step, extra = load_checkpoint(run / "checkpoint.npz")
    frame_times = sorted({t for t, _, _ in read_pvd(run / "cap.pvd")})
    assert 0 < t == frame_times[1] and step > 0
    assert not [name for name in files(run) if name.endswith(".tmp")]
    resume(run)
    assert_same_run(reference, run)


def _mount_command(options: str) -> list[str] | None:
    """A command prefix that runs its argument in a private mount namespace with a tmpfs
    mounted on "$0"; None where this machine does not allow it."""
    if shutil.which("unshare") is None:
        return None
    probe = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=1m tmpfs /mnt"],
                           capture_output=True)
    if probe.returncode != 0:
        return None
    return ["unshare", "-m", "sh", "-c", f'mount -t tmpfs -o {options} tmpfs "$1" && shift && '
                                         f'"$@"', "sh"]


@pytest.mark.parametrize("options, message", [("size=4m", "No space left on device"),
                                              ("size=4m,ro", "Read-only file system")])
def test_a_small_or_read_only_tmpfs(options, message, reference, tmp_path):
    """A real full disk (a 4 MB tmpfs: the frames and two checkpoints do not fit) and a read-only
    file system: one line, exit 2; the last checkpoint is intact and resumable."""
    prefix = _mount_command(options)
    if prefix is None:
        pytest.skip("tmpfs cannot be mounted here (test_disk_full_* cover a full disk)")
    disk, copy = tmp_path / "disk", tmp_path / "copy"
    disk.mkdir()
    script = (f'{sys.executable} -m pyotm.cli "$@"; rc=$?; cp -a {disk}/run {copy} 2>/dev/null; '
              f'exit $rc')
    result = subprocess.run([*prefix, str(disk), "sh", "-c", script, "sh", *RUN, "--out",
                             str(disk / "run")], capture_output=True, text=True, timeout=300)
    assert result.returncode == 2
    assert message in error_line(result.stderr)
    if "ro" in options.split(","):
        assert not copy.exists()
        return
    assert message in (copy / "run.log").read_text()
    assert not [name for name in files(copy) if name.endswith(".tmp")]
    t = load_checkpoint(copy / "checkpoint.npz")[2]
    assert t < T_END and t in {t for t, _, _ in read_pvd(copy / "cap.pvd")}  # a frame's
    resume(copy)
    assert_same_run(reference, copy)


# ---------------------------------------------------------------------------- bad configurations
_FLOATS = {("geometry", k): "> 0" for k in ("radius_of_curvature_m", "in_plane_radius_m",
                                             "thickness_m")}
_FLOATS.update({("erosion", "C"): "> 0", ("erosion", "epsilon_over_spacing"): "> 0",
                ("solver", "gamma"): "> 0", ("solver", "tol0"): "(0, 1)",
                ("solver", "cfl"): "(0, 1]", ("solver", "skin"): ">= 0",
                ("run", "t_end_s"): "> 0", ("run", "checkpoint_interval_s"): "> 0",
                ("resolution", "spacing_m"): "> 0"})
_INTS = {("run", "frames"): (1, configuration.MAX_FRAMES), ("run", "threads"): (1, 4096),
         ("resolution", "layers"): (1, None)}
_MATERIAL = ("density", "E", "G_c", "sigma_y", "n", "m1", "m2", "eps0_p", "epsdot0_p", "epsdot_t",
             "T_m", "l", "T0", "c_v")
_DRIVE = ("T_p", "c", "R_l")
_OUT_OF_RANGE = {"> 0": st.floats(max_value=0.0, allow_nan=False),
                 ">= 0": st.floats(max_value=-1e-300, allow_nan=False, allow_infinity=False),
                 "(0, 1)": st.one_of(st.floats(max_value=0.0), st.floats(min_value=1.0)),
                 "(0, 1]": st.one_of(st.floats(max_value=0.0), st.floats(min_value=1.0,
                                                                          exclude_min=True))}
_NOT_A_NUMBER = st.one_of(st.text(max_size=8), st.booleans(), st.dates(),
                          st.lists(st.integers(), max_size=3), st.just(float("inf")),
                          st.just(float("-inf")), st.just(float("nan")))


def _toml(value) -> str:
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if value != value else ("inf" if value == float("inf") else
                                             "-inf" if value == float("-inf") else repr(value))
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return str(value) if not hasattr(value, "isoformat") else value.isoformat()


@st.composite
def bad_entry(draw) -> tuple[str, str, str]:
    """One (section, key, TOML value) that the documentation says is invalid."""
    kind = draw(st.sampled_from(["range", "type", "int", "free", "unknown", "choice"]))
    if kind == "range":
        section, key = draw(st.sampled_from(sorted(_FLOATS)))
        return section, key, _toml(draw(_OUT_OF_RANGE[_FLOATS[(section, key)]]))
    if kind == "type":
        section, key = draw(st.sampled_from(sorted(_FLOATS)))
        return section, key, _toml(draw(_NOT_A_NUMBER))
    if kind == "int":
        (section, key), (low, high) = draw(st.sampled_from(sorted(_INTS.items())))
        bad = st.integers(max_value=low - 1) if high is None else st.one_of(
            st.integers(max_value=low - 1), st.integers(min_value=high + 1, max_value=2**62))
        return section, key, _toml(draw(st.one_of(bad, st.floats(allow_nan=False), st.text(max_size=4))))
    if kind == "free":
        section = draw(st.sampled_from(["material", "drive"]))
        key = draw(st.sampled_from(_MATERIAL if section == "material" else _DRIVE))
        value = draw(st.one_of(_NOT_A_NUMBER, st.floats(max_value=0.0)))
        return section, key, _toml(value)
    if kind == "unknown":
        section = draw(st.sampled_from(sorted(configuration.DEFAULTS) + ["nonsense"]))
        key = draw(st.from_regex(r"[a-z][a-z_]{0,10}", fullmatch=True))
        if key in configuration.DEFAULTS.get(section, {}) or key in _MATERIAL + _DRIVE + (
                "mode", "surface", "erosion_energy", "f", "T_max", "nu", "beta", "s", "Gamma0",
                "sigma_0", "c0"):
            key += "_x"
        return section, key, "1.0"
    section, key = draw(st.sampled_from([("resolution", "preset"), ("drive", "mode"),
                                         ("drive", "surface"), ("geometry", "surface"),
                                         ("material", "erosion_energy")]))
    return section, key, _toml(draw(st.text(min_size=1, max_size=10).filter(
        lambda v: v not in ("tiny", "default", "fine", "paper", "calibrated", "paper-literal",
                            "exposed", "back", "mid", "inner", "outer", "stored", "elastic",
                            "free"))))


@settings(max_examples=100, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(entry=bad_entry())
def test_generated_bad_configurations_give_one_line_and_exit_2(entry):
    """Each invalid value (by type, by range, unknown names, unknown choices) in an otherwise
    valid `tiny` configuration: exit 2, one line naming the key, nothing written anywhere (the
    run directory is not even created)."""
    section, key, value = entry
    text = f'[resolution]\npreset = "tiny"\n[{section}]\n{key} = {value}\n'
    if section == "resolution":
        text = f"[resolution]\n{key} = {value}\n" + ("layers = 1\n" if key == "spacing_m" else
                                                    'spacing_m = 5e-3\n' if key == "layers" else
                                                    "")
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        (folder / "c.toml").write_text(text, encoding="utf-8")
        err, out = io.StringIO(), io.StringIO()
        cwd = os.getcwd()
        os.chdir(folder)
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
                status = cli.main(["run", "cap", "--quiet", "--config", "c.toml", "--out", "run"])
        finally:
            os.chdir(cwd)
        assert status == 2, (text, err.getvalue())
        line = error_line(err.getvalue())
        assert line.startswith("pyotm: error: ") and (key in line or section in line), (text, line)
        assert sorted(p.name for p in folder.iterdir()) == ["c.toml"], text
        assert out.getvalue() == ""
