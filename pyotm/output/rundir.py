"""The run directory: its record of pyotm's own files, its lock, the run log, atomic writes.

Every file pyotm writes into a run directory is first recorded, by its name relative to the
directory, in the directory's manifest ``.pyotm-files`` (one name a line, appended before the
file is created).  ``--overwrite`` deletes exactly the recorded files (and the temporary files
``.NAME.XXXXXXXX.tmp`` of recorded names that a killed run can leave), never a file pyotm has
no record of writing; a file pyotm is about to write whose name it has not recorded is refused,
not overwritten.  The manifest is also the lock: a process that runs in the directory holds an
exclusive ``flock`` on it, which the kernel releases when the process ends, however it ends.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import logging
import os
import re
import socket
import tempfile
from pathlib import Path, PurePosixPath

from pyotm.errors import UserError

#: The manifest of a run directory (and its lock file).
MANIFEST = ".pyotm-files"
#: Sub-directory of the VTK frames.
FRAMES_DIR = "frames"
RUN_LOG = "run.log"
_LOG_HANDLER_TAG = "_pyotm_run_log"
#: The temporary file of ``atomic_path``: ``.NAME.`` + 8 characters of ``mkstemp`` + ``.tmp``.
_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.[A-Za-z0-9_]{8}\.tmp$")


class RunDirectoryExists(UserError):
    """The run directory holds files and ``overwrite`` was not requested."""

    def __init__(self, path: Path):
        self.path = path
        super().__init__(f"run directory '{path}' exists and is not empty; pass --overwrite to "
                         f"replace the files pyotm wrote there (other files in it are kept)")


class RunDirectoryInUse(UserError):
    """Another process holds the lock of the run directory."""


class RunDirectory:
    """An open run directory: it holds the directory's lock (``lock=True``) and records, in its
    manifest, the name of every file pyotm writes there (:meth:`record`).

    Use it as a context manager: inside, it is the *active* run directory, to which
    :func:`record_output` (called by ``atomic_path``, ``CsvSeries``, ``setup_run_log``) sends
    every path that lies in it.  ``adopt`` are glob patterns (relative names) of files that are
    taken as pyotm's own when the directory has no manifest yet (a run directory of an older
    pyotm): resume and report use it, ``--overwrite`` never does.
    """

    def __init__(self, path, *, lock: bool = True, adopt=()):
        self.path = Path(path).absolute()
        self._fd = None
        manifest = self.path / MANIFEST
        had_manifest = manifest.is_file()
        try:
            self._fd = os.open(manifest, os.O_RDWR | os.O_APPEND | os.O_CREAT | os.O_CLOEXEC,
                               0o666)
        except OSError as error:
            raise output_error(error, manifest) from None
        if lock:
            self._lock()
        self._names = self._read() if had_manifest else set()
        if not had_manifest:
            for name in sorted(self.files(adopt)):
                self._append(name)

    # ------------------------------------------------------------------ lock
    def _lock(self) -> None:
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = self._holder()
            os.close(self._fd)
            self._fd = None
            raise RunDirectoryInUse(f"run directory '{self.path}' is in use by another pyotm "
                                    f"process{holder}; wait until it ends (or stop it: it "
                                    f"checkpoints on Ctrl-C or SIGTERM)") from None
        except OSError as error:  # a file system without locks: say so, do not go on unlocked
            os.close(self._fd)
            self._fd = None
            raise UserError(f"cannot lock run directory '{self.path}': {error.strerror}") from None
        with contextlib.suppress(OSError):
            os.write(self._fd, f"# pid {os.getpid()} on {socket.gethostname()}\n".encode())

    def _holder(self) -> str:
        pids = [line.split()[2] for line in self._lines() if line.startswith("# pid ")]
        return f" (pid {pids[-1]})" if pids else ""

    # ------------------------------------------------------------------ manifest
    def _lines(self) -> list[str]:
        try:
            return (self.path / MANIFEST).read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return []

    def _read(self) -> set[str]:
        return {name for name in self._lines() if _safe_name(name)}

    @property
    def names(self) -> set[str]:
        """The recorded names, relative to the directory (``frames/`` for the frames folder)."""
        return set(self._names)

    def relative(self, path) -> str | None:
        """``path`` relative to the directory (POSIX), or None where it lies outside it."""
        path = Path(path).absolute()
        try:
            rel = path.relative_to(self.path)
        except ValueError:
            return None
        name = rel.as_posix()
        return name if _safe_name(name) else None

    def record(self, path, directory: bool = False) -> None:
        """Record ``path`` (a file, or a folder with ``directory=True``) as written by pyotm,
        before it is created.  A file that exists but was not recorded is refused (UserError):
        it is not pyotm's to replace."""
        name = self.relative(path)
        if name is None or name == MANIFEST:
            return
        name = name + "/" if directory else name
        if name in self._names:
            return
        path = Path(path)
        if not directory and (path.exists() or path.is_symlink()):
            raise UserError(f"'{path}' exists and pyotm has no record of writing it; it is kept: "
                            f"move it away or choose another run directory")
        self._append(name)

    def _append(self, name: str) -> None:
        try:
            os.write(self._fd, (name + "\n").encode("utf-8"))
        except OSError as error:
            raise output_error(error, self.path / MANIFEST) from None
        self._names.add(name)

    def files(self, patterns) -> set[str]:
        """Names (relative) of the existing files of the directory that match ``patterns``."""
        found = set()
        for pattern in patterns:
            for f in self.path.glob(pattern):
                if f.is_file() or f.is_symlink():
                    found.add(f.relative_to(self.path).as_posix())
        return found

    def unrecorded(self, patterns) -> list[str]:
        """Existing files matching ``patterns`` that pyotm did not record writing."""
        return sorted(self.files(patterns) - self._names)

    def stale_temporaries(self) -> list[Path]:
        """Temporary files ``.NAME.XXXXXXXX.tmp`` of recorded names, left by a killed run."""
        stale = []
        for folder in {PurePosixPath(n).parent for n in self._names if not n.endswith("/")}:
            directory = self.path / folder
            if not directory.is_dir() or directory.is_symlink():
                continue
            for f in directory.iterdir():
                match = _TEMPORARY.match(f.name)
                if match and (folder / match["name"]).as_posix() in self._names and f.is_file():
                    stale.append(f)
        return sorted(stale)

    def remove_stale_temporaries(self) -> list[Path]:
        """Delete :meth:`stale_temporaries`; returns them."""
        stale = self.stale_temporaries()
        for f in stale:
            with contextlib.suppress(FileNotFoundError):
                f.unlink()
        return stale

    def remove_recorded(self) -> None:
        """Delete every recorded file, their temporary files and the recorded folders that are
        then empty, and empty the manifest.  Nothing else is touched."""
        for f in self.stale_temporaries():
            with contextlib.suppress(FileNotFoundError):
                f.unlink()
        for name in sorted(self._names, key=lambda n: (n.endswith("/"), -n.count("/"), n)):
            f = self.path / name.rstrip("/")
            if name.endswith("/"):
                if f.is_dir() and not f.is_symlink() and not any(f.iterdir()):
                    f.rmdir()
            elif f.is_symlink() or f.is_file():
                f.unlink()
        os.ftruncate(self._fd, 0)
        self._names.clear()

    # ------------------------------------------------------------------ context
    def close(self) -> None:
        global _ACTIVE
        if _ACTIVE is self:
            _ACTIVE = None
        if self._fd is not None:
            os.close(self._fd)  # releases the lock
            self._fd = None

    def __enter__(self) -> RunDirectory:
        global _ACTIVE
        self._previous = _ACTIVE
        _ACTIVE = self
        return self

    def __exit__(self, *exc) -> None:
        global _ACTIVE
        self.close()
        _ACTIVE = getattr(self, "_previous", None)


_ACTIVE: RunDirectory | None = None


def _safe_name(name: str) -> bool:
    """A manifest entry that names something inside the directory (no ``..``, not absolute)."""
    if not name or name.startswith(("#", "/")) or "\x00" in name:
        return False
    parts = PurePosixPath(name.rstrip("/")).parts
    return bool(parts) and ".." not in parts and "." not in parts


def record_output(path, directory: bool = False) -> None:
    """Record ``path`` in the active run directory if it lies there (see :class:`RunDirectory`)."""
    if _ACTIVE is not None:
        _ACTIVE.record(path, directory=directory)


def remove_output(path) -> bool:
    """Delete the file ``path`` where the active run directory records it as pyotm's; returns
    whether it did. A file pyotm has no record of writing (or no active run directory) is kept:
    it may be the user's. What replaces a stale output (a checkpoint of another form) uses it."""
    if _ACTIVE is None:
        return False
    name = _ACTIVE.relative(path)
    if name is None or name not in _ACTIVE.names:
        return False
    with contextlib.suppress(FileNotFoundError):
        Path(path).unlink()
        return True
    return False


def on_ranks(ranks, action, root_only: bool = False):
    """``action()`` on every MPI rank of ``ranks`` (a :class:`pyotm.distributed.Ranks`; with
    ``root_only`` on rank 0 alone), with one outcome for all: where it raises a UserError or an
    OSError on any rank, every rank raises (the rank that failed its own error, the others a
    UserError with the message of the lowest rank that failed), so that they stop together
    instead of waiting for the failed one in the next collective. Another exception is raised
    again where it happened, and the others stop with a UserError naming that rank. Returns
    the result of ``action`` (None where it did not run). On one rank (``ranks`` None or of
    size 1) it is ``action()``."""
    if ranks is None or ranks.size == 1:
        return action()
    result, message, error = None, None, None
    if ranks.is_root or not root_only:
        try:
            result = action()
        except UserError as exc:
            message, error = str(exc), exc
        except OSError as exc:
            message, error = str(output_error(exc)), exc
        except Exception as exc:  # noqa: BLE001 (a fault of this rank: the others must not wait)
            message, error = f"MPI rank {ranks.rank} failed: {type(exc).__name__}: {exc}", exc
    if root_only:
        first = ranks.bcast(message)
    else:
        messages = ranks.gather(message)
        first = ranks.bcast(None if messages is None else
                            next((m for m in messages if m is not None), None))
    if first is not None:
        if error is not None:
            if isinstance(error, OSError) and not isinstance(error, UserError):
                raise output_error(error) from None
            raise error
        raise UserError(first)
    return result


def output_error(error: OSError, path=None) -> UserError:
    """A one-line UserError for a file that cannot be written (disk full, read-only, ...)."""
    target = path if path is not None else error.filename
    reason = error.strerror or str(error)
    if error.errno == errno.EFBIG:
        reason += " (the file size limit, ulimit -f, was reached)"
    if target is None:
        return OutputError(reason if reason.startswith("VTK could not write") else
                           f"cannot write the outputs: {reason}")
    return OutputError(f"cannot write '{target}': {reason}")


class OutputError(UserError, OSError):
    """A file of the run directory cannot be written (disk full, read-only, no permission).

    A ``UserError`` (reported in one line) that is still the ``OSError`` it was."""


def open_run_dir(path, *, overwrite: bool = False, resume: bool = False,
                 outputs=()) -> RunDirectory:
    """Create or open the run directory ``path`` and lock it; returns the :class:`RunDirectory`.

    A new run (``resume=False``): a missing directory is created with its parents, an empty one
    is used as is; a non-empty one raises ``RunDirectoryExists`` unless ``overwrite``, and is
    then cleaned of the files pyotm recorded writing there: any other file survives, and if a
    file matching ``outputs`` (the names the run will write) is not pyotm's the run is refused
    before anything is deleted.  ``resume=True``: the directory must exist; the temporary files
    a killed run left are deleted.
    """
    path = Path(path).absolute()
    if path.exists() and not path.is_dir():
        raise UserError(f"run directory '{path}' exists and is not a directory")
    if resume:
        if not path.is_dir():
            raise UserError(f"cannot resume: run directory '{path}' does not exist")
        run_dir = RunDirectory(path, adopt=outputs)
        run_dir.remove_stale_temporaries()
        return run_dir
    if path.is_dir() and any(p.name != MANIFEST for p in path.iterdir()):
        if not overwrite:
            raise RunDirectoryExists(path)
        run_dir = RunDirectory(path)
        try:
            foreign = run_dir.unrecorded(outputs)
            if foreign:
                shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
                raise UserError(f"run directory '{path}' holds {shown}, which pyotm has no record "
                                f"of writing ({MANIFEST}); --overwrite keeps them, and the run "
                                f"would replace them: move them away or choose another --out")
            run_dir.remove_recorded()
        except BaseException:
            run_dir.close()
            raise
        return run_dir
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UserError(f"cannot create run directory '{path}': {_reason(error, path)}") from None
    return RunDirectory(path)


def check_run_dir(path, overwrite: bool = False) -> None:
    """The refusals of :func:`open_run_dir` for a new run that need no lock and change nothing
    (a file in the way, a non-empty directory without ``overwrite``): a caller makes them
    before spending time on building the run."""
    path = Path(path).absolute()
    if path.exists() and not path.is_dir():
        raise UserError(f"run directory '{path}' exists and is not a directory")
    parent = next((p for p in path.parents if p.exists()), None)
    if parent is not None and not parent.is_dir():
        raise UserError(f"cannot create run directory '{path}': '{parent}' is a file, not a "
                        f"directory")
    if not overwrite and path.is_dir() and any(p.name != MANIFEST for p in path.iterdir()):
        raise RunDirectoryExists(path)


def _reason(error: OSError, path: Path) -> str:
    if isinstance(error, (FileExistsError, NotADirectoryError)) or error.errno == errno.ENOTDIR:
        parent = next((p for p in path.parents if p.exists()), None)
        if parent is not None and not parent.is_dir():
            return f"'{parent}' is a file, not a directory"
    return error.strerror or str(error)


def prepare_run_dir(path, overwrite: bool, outputs=()) -> Path:
    """:func:`open_run_dir` for a new run, unlocked at once; returns the absolute Path."""
    run_dir = open_run_dir(path, overwrite=overwrite, outputs=outputs)
    run_dir.close()
    return run_dir.path


class _RunLogHandler(logging.FileHandler):
    """The run log: a file that cannot be written (disk full) costs its lines, nothing else; the
    error that stops the run is reported on the command line."""

    def handleError(self, record) -> None:  # noqa: N802 (logging's name)
        pass


def setup_run_log(run_dir, level: int = logging.INFO) -> logging.Logger:
    """Return the ``pyotm`` logger, writing (appending) to ``run_dir/run.log``.

    Every ``pyotm.*`` module logger propagates to it.  Calling it again (e.g. a second run in the
    same process) replaces the previous run-log handler instead of duplicating lines.
    """
    logger = logging.getLogger("pyotm")
    close_run_log()
    path = Path(run_dir) / RUN_LOG
    record_output(path)
    try:
        handler = _RunLogHandler(path, mode="a", encoding="utf-8")
    except OSError as error:
        raise output_error(error, path) from None
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    setattr(handler, _LOG_HANDLER_TAG, True)
    logger.addHandler(handler)
    logger.setLevel(level)
    return logger


def close_run_log() -> None:
    """Remove (and close) the run-log handler of :func:`setup_run_log`, if any."""
    logger = logging.getLogger("pyotm")
    for handler in [h for h in logger.handlers if getattr(h, _LOG_HANDLER_TAG, False)]:
        logger.removeHandler(handler)
        handler.close()


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary Path next to ``path`` to write; on success fsync it and ``os.replace``
    it onto ``path``.

    If the body raises, the temporary file is deleted and ``path`` is left untouched, so a reader
    never sees a partially written file; an OSError (disk full, ...) becomes an ``OutputError``
    naming ``path``.  The temporary name is ``.NAME.XXXXXXXX.tmp``.
    """
    path = Path(path)
    record_output(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as error:
        raise output_error(error, path) from None
    try:
        try:
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        finally:
            os.close(fd)
        yield Path(tmp)
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException as error:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(error, OSError) and not isinstance(error, OutputError):
            # the write of path failed (disk full, ...): say which
            raise output_error(error, path) from None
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
