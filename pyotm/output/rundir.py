"""The run directory: creation without destroying user data, the run log, atomic file writes.

pyotm writes only the files matched by ``PYOTM_OUTPUTS`` (top level of the run directory) and
``frames/*.vtu``; ``prepare_run_dir(..., overwrite=True)`` removes exactly those and nothing else.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
from pathlib import Path

from pyotm.errors import UserError

#: Glob patterns (top level of a run directory) of the files pyotm writes.  ``.*.tmp`` are the
#: temporary files of ``atomic_write`` left behind by a killed run.
PYOTM_OUTPUTS = ("*.vtu", "*.vtp", "*.pvd", "*.csv", "summary.json", "checkpoint*.npz", "run.log",
                 "config.toml", "report.txt",
                 "*.png", ".*.tmp")
#: Sub-directory of the VTK frames, and the patterns of the frame files pyotm writes in it.
FRAMES_DIR = "frames"
FRAME_OUTPUTS = ("*.vtu", "*.vtp", ".*.tmp")

RUN_LOG = "run.log"
_LOG_HANDLER_TAG = "_pyotm_run_log"


class RunDirectoryExists(UserError):
    """The run directory holds files and ``overwrite`` was not requested."""

    def __init__(self, path: Path):
        self.path = path
        super().__init__(f"run directory '{path}' exists and is not empty; pass --overwrite to "
                         f"replace its pyotm outputs (other files in it are kept)")


def prepare_run_dir(path, overwrite: bool) -> Path:
    """Create the run directory ``path`` (and its parents) and return it as an absolute Path.

    An existing empty directory is used as is.  An existing non-empty one raises
    ``RunDirectoryExists`` unless ``overwrite``, in which case only pyotm's own outputs
    (``PYOTM_OUTPUTS``, ``frames/*.vtu``; ``frames/`` itself if it is then empty) are deleted:
    any other file the user keeps there survives.
    """
    path = Path(path).absolute()
    if path.exists() and not path.is_dir():
        raise UserError(f"run directory '{path}' exists and is not a directory")
    if path.is_dir() and any(path.iterdir()):
        if not overwrite:
            raise RunDirectoryExists(path)
        _remove_pyotm_outputs(path)
    path.mkdir(parents=True, exist_ok=True)
    return path


def _remove_pyotm_outputs(path: Path) -> None:
    for pattern in PYOTM_OUTPUTS:
        for f in path.glob(pattern):
            if f.is_file() or f.is_symlink():
                f.unlink()
    frames = path / FRAMES_DIR
    if frames.is_dir() and not frames.is_symlink():
        for pattern in FRAME_OUTPUTS:
            for f in frames.glob(pattern):
                if f.is_file() or f.is_symlink():
                    f.unlink()
        if not any(frames.iterdir()):
            frames.rmdir()


def setup_run_log(run_dir, level: int = logging.INFO) -> logging.Logger:
    """Return the ``pyotm`` logger, writing (appending) to ``run_dir/run.log``.

    Every ``pyotm.*`` module logger propagates to it.  Calling it again (e.g. a second run in the
    same process) replaces the previous run-log handler instead of duplicating lines.
    """
    logger = logging.getLogger("pyotm")
    for handler in [h for h in logger.handlers if getattr(h, _LOG_HANDLER_TAG, False)]:
        logger.removeHandler(handler)
        handler.close()
    handler = logging.FileHandler(Path(run_dir) / RUN_LOG, mode="a", encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    setattr(handler, _LOG_HANDLER_TAG, True)
    logger.addHandler(handler)
    logger.setLevel(level)
    return logger


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary Path next to ``path`` to write; on success fsync it and ``os.replace``
    it onto ``path``.

    If the body raises, the temporary file is deleted and ``path`` is left untouched, so a reader
    never sees a partially written file.  The temporary name is ``.NAME.XXXX.tmp``.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        try:
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        finally:
            os.close(fd)
        yield Path(tmp)
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    with contextlib.suppress(OSError):  # make the rename durable (POSIX)
        _fsync(path.parent)


@contextlib.contextmanager
def atomic_write(path, mode: str = "wb", **open_kwargs):
    """``atomic_path`` for a file object: yield it opened with ``mode``; replace ``path`` on
    success, leave it untouched if the body raises."""
    with atomic_path(path) as tmp, open(tmp, mode, **open_kwargs) as f:
        yield f


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fsync(path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
