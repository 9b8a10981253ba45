"""Run directory (refuse / clean only the files pyotm recorded writing, lock), run log, atomic
writes, CSV series."""

import logging
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from pyotm.errors import UserError
from pyotm.output.rundir import (MANIFEST, RunDirectoryExists, RunDirectoryInUse, atomic_write,
                                 open_run_dir, prepare_run_dir, record_output, setup_run_log)
from pyotm.output.series import CsvSeries, read_csv_series

PYOTM_FILES = ["cap.pvd", "velocity.csv", "summary.json", "checkpoint.npz", "run.log",
               "fragments.png", "frames/cap_mp_000000.vtu", "frames/cap_nodes_000000.vtu"]
#: the user's own files, with the names and extensions pyotm's outputs have too
USER_FILES = ["notes.txt", "case.toml", "frames/my_movie.mp4", "sub/velocity.csv", "data.npz",
              "my_measurements.csv", "photo_of_setup.png", "scan.vtu", "scan.pvd",
              "frames/my_scan.vtu", ".hidden.tmp", "checkpoint_001.npz"]
OUTPUTS = ("cap.pvd", "velocity.csv", "summary.json", "checkpoint.npz", "run.log", "fragments.png",
           "frames/cap_mp_*.vtu", "frames/cap_nodes_*.vtu")


def populate(root, names):
    for name in names:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(name)


def write_as_pyotm(root, names):
    """Write ``names`` the way a run does: recorded in the run directory's manifest first."""
    root.mkdir(parents=True, exist_ok=True)
    with open_run_dir(root, resume=True) as run_dir:
        for name in names:
            if (root / name).parent != root and not (root / name).parent.exists():
                record_output(root / name.split("/")[0], directory=True)
                (root / name).parent.mkdir()
            with atomic_write(root / name, "w") as f:
                f.write(name)
    return run_dir


def files(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


def test_creates_missing_directory_with_parents(tmp_path):
    run = prepare_run_dir(tmp_path / "a" / "b", overwrite=False)
    assert run.is_dir() and run.is_absolute()
    assert [p.name for p in run.iterdir()] == [MANIFEST]  # the manifest alone: still empty
    assert prepare_run_dir(run, overwrite=False) == run  # empty: reused


def test_refuses_non_empty_directory_and_touches_nothing(tmp_path):
    populate(tmp_path, USER_FILES)
    write_as_pyotm(tmp_path, PYOTM_FILES)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    with pytest.raises(RunDirectoryExists) as info:
        prepare_run_dir(tmp_path, overwrite=False)
    assert str(tmp_path) in str(info.value) and "--overwrite" in str(info.value)
    assert isinstance(info.value, UserError)
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before


def test_overwrite_removes_only_the_files_pyotm_recorded(tmp_path):
    """The user's *.csv, *.png, *.vtu, *.pvd, .*.tmp survive --overwrite: only what the manifest
    lists goes (and the temporary files of those names a killed run left)."""
    populate(tmp_path, USER_FILES)
    write_as_pyotm(tmp_path, PYOTM_FILES)
    populate(tmp_path, [".checkpoint.npz.abcd1234.tmp", "frames/.cap_mp_000000.vtu.x_y_z_12.tmp"])
    with open_run_dir(tmp_path, overwrite=True, outputs=OUTPUTS) as run_dir:
        assert run_dir.names == set()
    assert files(tmp_path) == sorted(USER_FILES + [MANIFEST])
    for name in USER_FILES:
        assert (tmp_path / name).read_text() == name


def test_overwrite_of_a_folder_without_a_manifest_deletes_nothing(tmp_path):
    """`--out . --overwrite` in a folder of CSVs and PNGs: nothing of it is pyotm's."""
    populate(tmp_path, USER_FILES)
    prepare_run_dir(tmp_path, overwrite=True, outputs=OUTPUTS)
    assert files(tmp_path) == sorted(USER_FILES + [MANIFEST])


def test_overwrite_refuses_to_replace_a_file_it_did_not_write(tmp_path):
    """A user's velocity.csv where the run would write its own: refused before anything is
    deleted, and a write to an unrecorded existing name is refused too."""
    write_as_pyotm(tmp_path, ["summary.json"])
    populate(tmp_path, ["velocity.csv"])
    with pytest.raises(UserError, match="velocity.csv.*no record"):
        prepare_run_dir(tmp_path, overwrite=True, outputs=OUTPUTS)
    assert files(tmp_path) == sorted([MANIFEST, "summary.json", "velocity.csv"])
    with open_run_dir(tmp_path, resume=True):
        with pytest.raises(UserError, match="no record of writing"):
            with atomic_write(tmp_path / "velocity.csv", "w") as f:
                f.write("pyotm's")
    assert (tmp_path / "velocity.csv").read_text() == "velocity.csv"


def test_manifest_entries_outside_the_directory_are_ignored(tmp_path):
    run = tmp_path / "run"
    write_as_pyotm(run, ["summary.json"])
    populate(tmp_path, ["precious.txt"])
    with open(run / MANIFEST, "a") as f:
        f.write("../precious.txt\n/etc/hostname\nsub/../../precious.txt\n")
    prepare_run_dir(run, overwrite=True)
    assert (tmp_path / "precious.txt").read_text() == "precious.txt"
    assert not (run / "summary.json").exists()


def test_overwrite_removes_empty_frames_dir_and_keeps_other_dirs(tmp_path):
    write_as_pyotm(tmp_path, ["frames/cap_mp_000000.vtu", "frames/cap_nodes_000000.vtu", "cap.pvd"])
    (tmp_path / "empty_user_dir").mkdir()
    prepare_run_dir(tmp_path, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == [MANIFEST, "empty_user_dir"]


def test_a_file_is_not_a_run_directory(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(UserError, match="not a directory"):
        prepare_run_dir(tmp_path / "f", overwrite=True)
    with pytest.raises(UserError, match="is a file, not a directory"):
        prepare_run_dir(tmp_path / "f" / "run", overwrite=False)
    assert (tmp_path / "f").read_text() == "x"


def test_one_process_at_a_time_in_a_run_directory(tmp_path):
    """The manifest's flock: a second opener (here another process) is refused with the pid of
    the holder, and the lock goes with the process however it ends."""
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        from pyotm.output.rundir import open_run_dir
        with open_run_dir({str(tmp_path)!r}, resume=True):
            print("locked", flush=True)
            time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(RunDirectoryInUse, match=rf"in use .*pid {holder.pid}"):
            open_run_dir(tmp_path, resume=True)
        with pytest.raises(RunDirectoryInUse):
            open_run_dir(tmp_path, overwrite=True)
    finally:
        holder.kill()
        holder.wait()
    open_run_dir(tmp_path, resume=True).close()  # SIGKILL released it


def test_resume_removes_the_temporary_files_of_a_killed_write(tmp_path):
    write_as_pyotm(tmp_path, ["checkpoint.npz", "frames/cap_mp_000000.vtu"])
    populate(tmp_path, [".checkpoint.npz.k1ll3d_1.tmp", "frames/.cap_mp_000000.vtu.abcdefgh.tmp",
                        ".notes.txt.abcdefgh.tmp"])
    with open_run_dir(tmp_path, resume=True):
        pass
    assert files(tmp_path) == sorted([MANIFEST, ".notes.txt.abcdefgh.tmp", "checkpoint.npz",
                                      "frames/cap_mp_000000.vtu"])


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


def test_reading_a_series_with_a_row_cut_short_or_corrupt(tmp_path):
    """A last row without its line end (a kill or a full disk in the middle of the row) is left
    out, even where it parses (1.2 of 1.25); a malformed row before it is named."""
    path = tmp_path / "v.csv"
    path.write_text("t_s,v_m_per_s\r\n0.0,1.0\r\n1.0,1.25\r\n2.0,1.2")
    assert list(read_csv_series(path)["v_m_per_s"]) == [1.0, 1.25]
    path.write_text("t_s,v_m_per_s\r\n0.0,1.0\r\n1.0\r\n2.0,3.0\r\n")
    with pytest.raises(UserError, match=r"v.csv', line 3: 1 values"):
        read_csv_series(path)
    path.write_text("t_s,v_m_per_s\r\n0.0,abc\r\n")
    with pytest.raises(UserError, match="line 2"):
        read_csv_series(path)
