"""Run directory (refuse / clean only pyotm's files), run log, atomic writes, CSV series."""

import logging

import numpy as np
import pytest

from pyotm.errors import UserError
from pyotm.output.rundir import (RunDirectoryExists, atomic_write, prepare_run_dir,
                                 setup_run_log)
from pyotm.output.series import CsvSeries, read_csv_series

PYOTM_FILES = ["cap.pvd", "velocity.csv", "summary.json", "checkpoint.npz", "checkpoint_001.npz",
               "run.log", "fragments.png", "frames/cap_mp_000000.vtu", ".checkpoint.npz.x1.tmp"]
USER_FILES = ["notes.txt", "case.toml", "frames/my_movie.mp4", "sub/velocity.csv", "data.npz"]


def populate(root, names):
    for name in names:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(name)


def test_creates_missing_directory_with_parents(tmp_path):
    run = prepare_run_dir(tmp_path / "a" / "b", overwrite=False)
    assert run.is_dir() and run.is_absolute() and not any(run.iterdir())
    assert prepare_run_dir(run, overwrite=False) == run  # empty: reused


def test_refuses_non_empty_directory_and_touches_nothing(tmp_path):
    populate(tmp_path, PYOTM_FILES + USER_FILES)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    with pytest.raises(RunDirectoryExists) as info:
        prepare_run_dir(tmp_path, overwrite=False)
    assert str(tmp_path) in str(info.value) and "--overwrite" in str(info.value)
    assert isinstance(info.value, UserError)
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before


def test_overwrite_removes_only_pyotm_outputs(tmp_path):
    populate(tmp_path, PYOTM_FILES + USER_FILES)
    prepare_run_dir(tmp_path, overwrite=True)
    left = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert left == sorted(USER_FILES)
    for name in USER_FILES:
        assert (tmp_path / name).read_text() == name


def test_overwrite_removes_empty_frames_dir_and_keeps_other_dirs(tmp_path):
    populate(tmp_path, ["frames/cap_mp_000000.vtu", "frames/cap_nodes_000000.vtu", "cap.pvd"])
    (tmp_path / "empty_user_dir").mkdir()
    prepare_run_dir(tmp_path, overwrite=True)
    assert [p.name for p in tmp_path.iterdir()] == ["empty_user_dir"]


def test_a_file_is_not_a_run_directory(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(UserError, match="not a directory"):
        prepare_run_dir(tmp_path / "f", overwrite=True)
    assert (tmp_path / "f").read_text() == "x"


def test_run_log_collects_pyotm_loggers_once(tmp_path):
    logger = setup_run_log(tmp_path)
    logging.getLogger("pyotm.solver").info("step %d", 1)
    logger = setup_run_log(tmp_path)  # set up again: no duplicated lines
    logging.getLogger("pyotm.solver").warning("dt reduced")
    logging.getLogger("pyotm.solver").debug("not at INFO")
    for handler in logger.handlers:
        handler.flush()
    lines = (tmp_path / "run.log").read_text().splitlines()
    assert len(lines) == 2
    assert lines[0].endswith("INFO pyotm.solver: step 1")
    assert lines[1].endswith("WARNING pyotm.solver: dt reduced")
    for handler in list(logger.handlers):
        logger.removeHandler(handler)
        handler.close()


def test_atomic_write_leaves_target_untouched_on_error(tmp_path):
    target = tmp_path / "summary.json"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_write(target, "w") as f:
            f.write("new, half")
            raise RuntimeError("killed")
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == [target.name]
    with atomic_write(target, "w") as f:
        f.write("new")
    assert target.read_text() == "new"


COLUMNS = ["t_s", "v_m_per_s", "E_kin_J", "n_failed"]


def test_csv_series_rows_are_on_disk_after_each_append(tmp_path):
    path = tmp_path / "velocity.csv"
    series = CsvSeries(path, COLUMNS)
    assert path.read_text().splitlines() == [",".join(COLUMNS)]
    t = np.linspace(0.0, 1e-5, 5) / 3.0
    for k, tk in enumerate(t):
        series.append([tk, 1.0 / (k + 3), np.pi * k, k])
        data = read_csv_series(path)  # read while the series is still open, as after a kill
        assert len(data["t_s"]) == k + 1
    series.append({"t_s": 1.0, "v_m_per_s": 2.0, "E_kin_J": 3.0, "n_failed": 4})
    series.close()
    data = read_csv_series(path)
    assert list(data) == COLUMNS
    assert np.array_equal(data["t_s"][:5], t)  # repr: bit-identical round trip
    assert np.array_equal(data["v_m_per_s"][:5], 1.0 / (np.arange(5) + 3))
    assert path.read_text().splitlines()[2].endswith(",1")  # integers stay integers


def test_csv_series_rejects_bad_rows(tmp_path):
    with CsvSeries(tmp_path / "s.csv", COLUMNS) as series:
        with pytest.raises(ValueError, match="4"):
            series.append([1.0, 2.0])
        with pytest.raises(ValueError, match="columns"):
            series.append({"t_s": 0.0})
    with pytest.raises(ValueError, match="distinct"):
        CsvSeries(tmp_path / "s.csv", ["t_s", "t_s"])


def test_csv_series_resume_drops_rows_after_checkpoint_time(tmp_path):
    path = tmp_path / "energies.csv"
    with CsvSeries(path, COLUMNS) as series:
        for k in range(6):
            series.append([k * 1e-6, k, k, k])
    with open(path, "a") as f:
        f.write("6e-06,6.0,6")  # a row cut short by a kill
    with CsvSeries(path, COLUMNS, resume_from=3e-6) as series:
        assert list(read_csv_series(path)["t_s"]) == [0.0, 1e-6, 2e-6, 3e-6]
        series.append([3.5e-6, 9, 9, 9])
    data = read_csv_series(path)
    assert list(data["t_s"]) == [0.0, 1e-6, 2e-6, 3e-6, 3.5e-6]
    assert list(data["v_m_per_s"]) == [0, 1, 2, 3, 9]


def test_csv_series_resume_needs_the_same_header(tmp_path):
    path = tmp_path / "v.csv"
    CsvSeries(path, ["t_s", "v_m_per_s"]).close()
    with pytest.raises(UserError, match="header"):
        CsvSeries(path, ["t_s", "u_m_per_s"], resume_from=0.0)
    with pytest.raises(UserError, match="not found"):
        CsvSeries(tmp_path / "missing.csv", ["t_s"], resume_from=0.0)
