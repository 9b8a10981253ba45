"""Running a case to the end: time loop, observers, checkpoints, resume, and the run directory.

A :class:`~pyotm.cases.base.Case` is what a case's ``build(config)`` makes of a configuration:
the :class:`~pyotm.solver.Problem`, its observers, the reference values and the effective
parameters. :func:`run_case` advances it and writes, in the run directory: ``config.toml`` (the
full effective configuration), ``run.log``, ``energies.csv`` (the energy balance, every case),
what the case's observers record (:mod:`pyotm.observers`; the cap: ``velocity.csv``,
``erosion.csv``, ``fragments.csv``), frames (``frames/*.vtu`` + ``<case>.pvd``; on several
ranks a ``.vtu`` piece per rank and a ``.pvtu``), ``checkpoint.npz`` (on several ranks a piece
per rank and the manifest ``checkpoint.json``), ``summary.json`` and the plots of
:mod:`pyotm.report`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import signal
import sys
import tempfile
import threading
import time as wall_clock
from pathlib import Path

import numpy as np

from . import __version__, config as configuration, report
from ._build import kernel_build
from .errors import SimulationError, UserError
from .observers import EnergyBalance, RunEnd
from .output.checkpoint import (CHECKPOINT, MANIFEST as CHECKPOINT_MANIFEST, PIECES_DIR,
                                find_checkpoint, load_checkpoint, load_checkpoint_share,
                                remove_distributed_checkpoint, save_checkpoint,
                                save_distributed_checkpoint)
from .output.rundir import (FRAMES_DIR, RUN_LOG, RunDirectory, atomic_write, check_run_dir,
                            close_run_log, on_ranks, open_run_dir, output_error, setup_run_log)
from .output.vtk import FrameWriter, material_point_fields, node_fields
from .assembly import interpolate_to_points
from ._threads import limited_blas, using_threads
from .binding import proc_bind
from .accounting import RunAccounting
from .distributed import Ranks, check_ranks
from .distributed_fragments import body_fragments
from .solver import Simulation
from .state import shared_initial_state

log = logging.getLogger("pyotm.run")

CONFIG = "config.toml"
#: the checkpoint's ``extra`` entry of the run record: configuration and accounting
RUN_RECORD = "run_record"


#: the part of the configuration a resume may change: the end, the frames, the threads
RESUMABLE = ("t_end_s", "frames", "checkpoint_interval_s", "threads", "rebalance_imbalance")
SUMMARY = "summary.json"
#: relative tolerance of "the run has reached t_end" and of "a frame time has been reached"
_TIME_TOL = 1e-12


def run_outputs(case_name: str) -> tuple[str, ...]:
    """Glob patterns (relative to the run directory) of every file a run of ``case_name``
    writes; a new run refuses to start where one of them exists and is not pyotm's."""
    from .cases import get_case

    return (CONFIG, RUN_LOG, CHECKPOINT, CHECKPOINT_MANIFEST, f"{PIECES_DIR}/*/*.npz", SUMMARY,
            *EnergyBalance.outputs, *get_case(case_name).outputs, f"{case_name}.pvd",
            *report.OUTPUTS, f"{FRAMES_DIR}/{case_name}_mp_*.vtu",
            f"{FRAMES_DIR}/{case_name}_mp_*.pvtu", f"{FRAMES_DIR}/{case_name}_nodes_*.vtu")


# ------------------------------------------------------------------------------ memory guard
#: Peak resident memory of a run: a base (Python, numpy, scipy, VTK, the renderer) plus a cost
#: per material point that covers its share of the nodes, the max-ent shape functions and
#: their Verlet lists, the eigenerosion neighbourhoods and the solver's work arrays.  Measured
#: (peak resident set of whole runs, 2 threads, the cap at default / fine to 20 us / paper
#: resumed at 18 us: 44,046 / 264,645 / 899,184 points, 284 / 866 / 2,462 MB; benchmarks/
#: RESULTS.md) at 2.55 kB a point over a 170 MB base; the estimate takes 3.5 kB and a 400 MB
#: base.
MEMORY_BASE_BYTES = 400e6
MEMORY_BYTES_PER_POINT = 3.5e3


def estimate_memory(n_material_points: float) -> float:
    """Estimated peak memory [bytes] of a run with ``n_material_points``."""
    return MEMORY_BASE_BYTES + MEMORY_BYTES_PER_POINT * n_material_points


def available_memory() -> float | None:
    """Memory this process can still use [bytes]: the least of MemAvailable (/proc/meminfo), the
    cgroup's limit less its use and RLIMIT_AS; None where none of them is known."""
    known = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                known.append(float(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    for limit, usage in (("memory.max", "memory.current"),                 # cgroup v2
                         ("memory/memory.limit_in_bytes", "memory/memory.usage_in_bytes")):
        try:
            text = (Path("/sys/fs/cgroup") / limit).read_text().strip()
            if text != "max" and float(text) < 2**60:
                known.append(float(text) - float((Path("/sys/fs/cgroup") / usage).read_text()))
        except (OSError, ValueError):
            pass
    try:
        import resource
        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            known.append(float(soft))
    except (ImportError, OSError, ValueError):
        pass
    return min(known) if known else None


def check_memory(size: tuple[int, int] | None, what: str) -> None:
    """Refuse (UserError, with the estimate) a run of ``size = (nodes, material points)`` that
    would not fit in the memory available; ``what`` names the resolution in the message."""
    if size is None:
        return
    n_nodes, n_points = size
    need, have = estimate_memory(n_points), available_memory()
    if have is not None and need > have:
        raise UserError(f"{what} would make about {n_nodes:.3g} nodes and {n_points:.3g} material "
                        f"points, which need about {_gigabytes(need)} of memory; this machine has "
                        f"{_gigabytes(have)} available: choose a coarser resolution")


def _gigabytes(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


# ------------------------------------------------------------------------------ running
class Interrupted(KeyboardInterrupt):
    """The run stopped on SIGINT or SIGTERM; ``checkpointed`` says whether the state at
    ``time`` / ``step`` was saved (a stop between two steps) or the last checkpoint is kept."""

    def __init__(self, signal_name: str, run_dir: Path, time: float | None = None,
                 step: int | None = None, checkpointed: bool = False):
        super().__init__(signal_name)
        self.signal_name, self.run_dir = signal_name, run_dir
        self.time, self.step, self.checkpointed = time, step, checkpointed


def run_case(config: dict | None, build_case, out_dir, *, overwrite: bool = False,
             resume: bool = False, progress: bool = True, resume_overrides: dict | None = None,
             estimate_size=None, ranks: Ranks | None = None) -> dict:
    """Run the case that ``build_case(config)`` builds (None: the registered case that
    ``[case] name`` names, :mod:`pyotm.cases`); returns the summary (also in summary.json).

    Bad input raises ``UserError`` before the run directory is created or touched: the
    configuration is validated, the case built and its memory checked first
    (``estimate_size(config) -> (nodes, material points)``; by default the registered case's).
    The run directory is locked while the run goes on.

    ``resume=True`` continues the run in ``out_dir`` from its checkpoint with its recorded
    configuration (``config`` is not used); ``resume_overrides`` may change ``[run]`` ``t_end_s``
    (to a later end, or any end not before the checkpoint), ``frames`` (the number of frames
    over the whole new run; by default the frame interval is kept), ``checkpoint_interval_s``
    and ``threads``.  A run that has reached its end and written its summary is left as it is
    (the summary is returned with ``"resumed": "already finished"``).

    ``ranks``: the MPI ranks of a distributed run (:class:`~pyotm.distributed.Ranks`; default
    one). Every rank builds the case and takes its share of the material points; rank 0
    writes the run directory, but for the pieces of the frames and checkpoints, which every
    rank writes of its own points (:class:`~pyotm.output.vtk.FrameWriter`,
    :func:`~pyotm.output.checkpoint.save_distributed_checkpoint`); the others write what their
    observers record into a temporary directory of their own, which goes at the end. Every
    rank raises the same UserError; rank 0 returns the summary, the others
    ``{"status": ..., "rank": r}``.
    """
    from .cases import get_case

    ranks = Ranks() if ranks is None else ranks
    if resume:
        return _resume(build_case, Path(out_dir), resume_overrides or {}, progress, ranks)
    definition = get_case(config["case"]["name"])
    _on_root(ranks, lambda: check_run_dir(out_dir, overwrite))
    estimate_size = estimate_size or definition.estimate_size
    if estimate_size is not None:
        check_memory(estimate_size(config), definition.resolution_text(config))
    case = _built(build_case or definition.build, config, ranks)
    body = case.problem.material_points
    check_ranks(ranks.size, len(body) - int(np.count_nonzero(body.discarded)))
    del body  # a distributed run keeps its own points of it: the rest goes with the split
    run_dir = _on_root(ranks, lambda: open_run_dir(out_dir, overwrite=overwrite,
                                                   outputs=run_outputs(case.name)))
    with _entered(run_dir), _rank_directory(ranks, Path(out_dir)) as out:
        with _logged_errors(out, setup=True):
            with atomic_write(out / CONFIG, "w") as handle:
                handle.write(configuration.to_toml(config))
            log.info("pyotm %s: starting %s", __version__, out)
            sim = _simulation(case, config, ranks)
            with _run_threads(sim):
                return _time_loop(sim, case, config, out, None, progress,
                                  run_dir=Path(out_dir).absolute())


def _built(build, config: dict, ranks: Ranks):
    """The case ``build(config)`` makes; on several ranks, with the points' starting state
    shared (:func:`~pyotm.state.shared_initial_state`): each rank makes its own points' when it
    takes its share of the body."""
    with shared_initial_state() if ranks.size > 1 else contextlib.nullcontext():
        return build(config)


def _simulation(case, config: dict, ranks: Ranks) -> Simulation:
    """The Simulation of ``case`` on ``ranks`` (a UserError, the same on every rank, where the
    ranks cannot share its points), with ``[run] threads`` OpenMP threads; where neither it nor
    ``OMP_NUM_THREADS`` says how many, the ranks on one machine share its cores
    (:meth:`~pyotm.distributed.Ranks.cores_per_rank`) instead of each taking all of them."""
    threads = config["run"]["threads"]
    if threads is None and ranks.size > 1 and "OMP_NUM_THREADS" not in os.environ:
        threads = ranks.cores_per_rank()
    return Simulation(case.problem, threads=threads, ranks=ranks)


@contextlib.contextmanager
def _run_threads(sim: Simulation):
    """The run's OpenMP threads for everything it does, between the steps too, and
    ``_threads.BLAS_THREADS`` for the BLAS under numpy."""
    with using_threads(sim.threads), limited_blas():
        yield


def _on_root(ranks: Ranks, action):
    """``action()`` on rank 0 (its result there, None elsewhere); a UserError (or an OSError) it
    raises is raised on every rank, so that all stop with the same message."""
    return on_ranks(ranks, action, root_only=True)


def _entered(run_dir):
    """The run directory's lock where this rank holds it (rank 0), else nothing."""
    return contextlib.nullcontext() if run_dir is None else run_dir


@contextlib.contextmanager
def _rank_directory(ranks: Ranks, out: Path):
    """The directory this rank writes into: the run directory ``out`` on rank 0; on the
    others a temporary one (with copies of the run's tables, which a resumed observer reads),
    removed at the end."""
    if ranks.is_root:
        yield out.absolute()
        return
    scratch = Path(tempfile.mkdtemp(prefix=f"pyotm-rank{ranks.rank}-"))
    try:
        for table in out.glob("*.csv"):
            shutil.copy(table, scratch / table.name)
        yield scratch
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _check_same_points(saved, built, checkpoint: Path, ranks: Ranks) -> None:
    """The material points of a checkpoint (a body, or a rank's ``PointShare``) are those the
    case builds, point by point: their reference volumes agree. A checkpoint holds its points
    by number, so one written by a pyotm that numbered the case differently would resume with
    the state of each point on another one."""
    if hasattr(saved, "ids"):  # a share: the points of these global ids
        saved_volume, volume = saved.material_points.volume0, built.volume0[saved.ids]
    else:
        saved_volume, volume = saved.volume0, built.volume0
    if not all(ranks.allgather(bool(np.array_equal(saved_volume, volume)))):  # on every rank
        raise UserError(f"checkpoint {checkpoint} numbers its material points otherwise than "
                        f"this pyotm builds the case (their reference volumes differ): resume "
                        f"it with the pyotm version that wrote it (summary.json, pyotm_version)")


def _resume(build_case, out: Path, overrides: dict, progress: bool, ranks: Ranks) -> dict:
    out = out.absolute()
    if not (out / CONFIG).is_file():
        raise UserError(f"cannot resume: {out / CONFIG} does not exist")
    checkpoint = find_checkpoint(out)  # checkpoint.npz, or the manifest of a distributed run's
    if checkpoint is None:
        raise UserError(f"cannot resume: {out / CHECKPOINT} does not exist")
    recorded = configuration.validate(configuration.load_toml(out / CONFIG))
    run_dir = _on_root(ranks, lambda: open_run_dir(out, resume=True,
                                                   outputs=run_outputs(recorded["case"]["name"])))
    with _entered(run_dir), _rank_directory(ranks, out) as mine, \
            _logged_errors(mine, setup=True):
        # the pieces of a distributed checkpoint in shares over several ranks, else the body
        shared = ranks.size > 1 and checkpoint.name == CHECKPOINT_MANIFEST
        nodes, mp, t, step, extra = (load_checkpoint_share(checkpoint, ranks) if shared else
                                     load_checkpoint(checkpoint))
        n_points = mp.n_points if shared else len(mp)
        record = extra.pop(RUN_RECORD, None) or {}
        _check_same_run(recorded, record.get("config"), out)
        config = _resumed_config(recorded, overrides, t)
        summary = _read_summary(out)
        if _reached(t, config) and summary.get("status") == "finished" \
                and summary.get("t_end_s") == t:
            if overrides.get("frames") is not None:
                raise UserError(f"the run in {out} is finished (t = {t:.6g} s): the number of "
                                f"frames applies to the frames still to come; give a later end "
                                f"time to continue it")
            if not (out / "report.txt").is_file() and ranks.is_root:  # killed while reporting
                log.info("resume: the run is finished at t = %.6e s; writing its report", t)
                report.make_report(out)
            else:
                log.info("resume: the run is finished at t = %.6e s; nothing to do", t)
            summary["resumed"] = "already finished"
            return summary
        from .cases import get_case
        case = _built(build_case or get_case(config["case"]["name"]).build, config, ranks)
        if (len(nodes), n_points) != (len(case.problem.nodes), len(case.problem.material_points)):
            raise UserError(f"checkpoint {checkpoint} holds {len(nodes)} nodes and {n_points} "
                            f"material points, but {out / CONFIG} makes {len(case.problem.nodes)} "
                            f"and {len(case.problem.material_points)}: config.toml was changed "
                            f"after the run started")
        _check_same_points(mp, case.problem.material_points, checkpoint, ranks)
        if config != recorded and ranks.is_root:
            with atomic_write(out / CONFIG, "w") as handle:
                handle.write(configuration.to_toml(config))
        log.info("pyotm %s: resuming %s", __version__, out)
        sim = _simulation(case, config, ranks)
        (sim.restore_share if shared else sim.restore)(nodes, mp, t, step, extra)
        del nodes, mp  # what was read: a distributed run keeps its own points of it
        log.info("resumed at step %d, t = %.6e s (t_end = %.6e s, %d frames)", step, t,
                 config["run"]["t_end_s"], config["run"]["frames"])
        with _run_threads(sim):
            return _time_loop(sim, case, config, mine, record, progress, run_dir=out)


def _check_same_run(recorded: dict, at_checkpoint: dict | None, out: Path) -> None:
    """The configuration of ``config.toml`` is the one the checkpoint was computed with, except
    for the [run] keys a resume may change."""
    if at_checkpoint is None:  # a checkpoint of an older pyotm: the sizes are checked instead
        return
    # a key the checkpoint's pyotm did not have yet ran as its default (a new key's default is
    # the behaviour from before it)
    fallback = configuration.defaults(recorded["case"]["name"])
    for section in sorted(set(recorded) | set(at_checkpoint)):
        a = {**fallback.get(section, {}), **at_checkpoint.get(section, {})}
        b = recorded.get(section, {})
        for key in sorted(set(a) | set(b)):
            if section == "run" and key in RESUMABLE:
                continue
            if a.get(key) != b.get(key):
                raise UserError(f"cannot resume: {out / CONFIG} has [{section}] {key} = "
                                f"{b.get(key)!r} but the checkpoint was computed with "
                                f"{a.get(key)!r}; restore config.toml, or start a new run")


def _resumed_config(recorded: dict, overrides: dict, t: float) -> dict:
    """The recorded configuration with the [run] overrides of a resume, validated."""
    config = configuration.merge(recorded, {"run": {k: v for k, v in overrides.items()
                                                    if v is not None}}, "resume")
    run = config["run"]
    if overrides.get("t_end_s") is not None and overrides.get("frames") is None:
        # keep the frame interval of the recorded run
        interval = recorded["run"]["t_end_s"] / recorded["run"]["frames"]
        run["frames"] = max(1, min(configuration.MAX_FRAMES, round(run["t_end_s"] / interval)))
    configuration.validate(config)
    if overrides.get("t_end_s") is not None and run["t_end_s"] < t * (1 - _TIME_TOL):
        raise configuration.ParameterError(
            "run", "t_end_s", run["t_end_s"], f"at least the time of the checkpoint, {t!r} s")
    return config


def _reached(t: float, config: dict) -> bool:
    return t >= config["run"]["t_end_s"] * (1 - _TIME_TOL)


def _read_summary(out: Path) -> dict:
    try:
        summary = json.loads((out / SUMMARY).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return summary if isinstance(summary, dict) else {}


@contextlib.contextmanager
def _logged_errors(out: Path, setup: bool):
    """Write the cause of a run that stops into run.log (``setup``: open the log first); an
    OSError (disk full, read-only) becomes a one-line UserError."""
    if setup:
        setup_run_log(out)
    try:
        yield
    except SimulationError:
        raise  # logged where it happens, with what is kept
    except Interrupted as stop:
        log.warning("stopped by %s%s; resume with: pyotm run --resume %s", stop.signal_name,
                    f" at t = {stop.time:.6e} s, step {stop.step}, checkpoint written"
                    if stop.checkpointed else "; the last checkpoint is kept", out)
        raise
    except KeyboardInterrupt:
        log.warning("interrupted; the last checkpoint is kept; resume with: pyotm run --resume %s",
                    out)
        raise
    except UserError as error:
        log.error("%s", error)
        raise
    except OSError as error:
        converted = output_error(error)
        log.error("%s", converted)
        raise converted from None
    finally:
        close_run_log()


class _StopRequest:
    """SIGINT and SIGTERM while the time loop runs: the first one asks the loop to stop after
    the step in progress (and to checkpoint); a second one interrupts at once."""

    def __init__(self):
        self.signal_name = None
        self._previous = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for number in (signal.SIGINT, signal.SIGTERM):
                self._previous[number] = signal.signal(number, self._handle)
        return self

    def _handle(self, number, frame):
        if self.signal_name is not None:
            raise Interrupted(signal.Signals(number).name, Path())
        self.signal_name = signal.Signals(number).name

    def __exit__(self, *exc):
        for number, handler in self._previous.items():
            signal.signal(number, handler)


def _time_loop(sim: Simulation, case, config: dict, out: Path, record: dict | None,
               progress: bool, run_dir: Path) -> dict:
    """Advance ``sim`` to t_end with its outputs; ``record`` is the run record of the checkpoint
    it was restored from (None: a new run at t = 0). The energy balance and the case's observers
    record every step (:mod:`pyotm.observers`) into ``out``, this rank's directory; frames and
    checkpoints are written here, into the run directory ``run_dir`` (on every rank: a
    distributed run's ranks write their pieces of them)."""
    resumed = record is not None
    t_end = config["run"]["t_end_s"]
    frame_times = np.linspace(0.0, t_end, config["run"]["frames"] + 1)
    start_time = sim.time if resumed else None
    observers = [EnergyBalance(), *case.observers]
    # the last frame (with the fragments) is written after the final checkpoint: a resume from
    # that checkpoint writes it again
    ranks = sim.ranks
    frames = FrameWriter(run_dir, case.name, resume_from=None if start_time is None else
                         (np.nextafter(start_time, -1.0) if _reached(start_time, config)
                          else start_time), ranks=ranks)
    next_frame = (int(np.count_nonzero(frame_times * (1 - _TIME_TOL) <= sim.time))
                  if resumed else 0)
    accounting = RunAccounting(sim, record)
    last_checkpoint = wall_clock.perf_counter()
    bar = _progress_bar(progress and ranks.is_root, t_end, sim.time)
    status, error = "finished", None
    started = []
    try:
        for observer in observers:
            observer.start(sim, out, start_time)
            started.append(observer)
        with _StopRequest() as stop:
            if not resumed:
                _write_frame(sim, case, frames)
                next_frame = 1
                _checkpoint(sim, run_dir, accounting, config)
            while sim.time < t_end * (1 - _TIME_TOL):
                t_before = sim.time
                sim.step()
                for observer in observers:
                    observer.after_step(sim, t_before)
                if next_frame < len(frame_times) and \
                        sim.time >= frame_times[next_frame] * (1 - _TIME_TOL):
                    if sim.time < t_end * (1 - _TIME_TOL):  # the last frame comes below
                        _write_frame(sim, case, frames)
                    next_frame += 1
                    _checkpoint(sim, run_dir, accounting, config)
                    last_checkpoint = wall_clock.perf_counter()
                    if sim.rebalance(config["run"]["rebalance_imbalance"]):
                        log.info("re-balanced the ranks at t = %.6e s (step %d)", sim.time,
                                 sim.step_count)
                else:
                    # rank 0's clock and signals decide for every rank (checkpoints gather)
                    due, stop.signal_name = ranks.bcast((
                        wall_clock.perf_counter() - last_checkpoint
                        > config["run"]["checkpoint_interval_s"] or bool(stop.signal_name),
                        stop.signal_name))
                    if due:
                        _checkpoint(sim, run_dir, accounting, config)
                        last_checkpoint = wall_clock.perf_counter()
                if stop.signal_name and sim.time < t_end * (1 - _TIME_TOL):
                    raise Interrupted(stop.signal_name, out, sim.time, sim.step_count, True)
                bar.update(min(sim.time, t_end) - min(t_before, t_end))  # the last step overshoots
                bar.set_postfix_str(", ".join([f"step {sim.step_count}", *(
                    o.progress() for o in observers if hasattr(o, "progress"))]))
    except SimulationError as exc:
        status, error = "failed", str(exc)
        log.error("simulation stopped: %s; the last good checkpoint and frames are kept", exc)
        if ranks.size > 1:  # the other ranks wait in a collective of the step: end them all
            print(f"pyotm: the simulation stopped on MPI rank {ranks.rank}: {exc}; the last good "
                  f"checkpoint and frames are kept", file=sys.stderr, flush=True)
            for observer in started:  # their tables complete, before the process ends
                observer.close()
            started = []
            _summarise_failed_rank(sim, case, config, observers, run_dir, error,
                                   accounting.totals(collective=False))
            ranks.abort(3)
    except Interrupted as stop:
        stop.run_dir = out
        raise
    finally:
        bar.close()
        for observer in started:
            observer.close()
    totals = accounting.totals()
    totals["mpi_payload_bytes_per_rank"] = ranks.gather(ranks.payload_bytes)  # the steps'
    totals["mpi_ghosts_per_rank"] = ranks.gather(tuple(sim.ghosts_held))
    if status == "finished":
        for observer in observers:
            if hasattr(observer, "on_every_rank_at_end"):
                observer.on_every_rank_at_end(sim)
    body = None  # what the report draws of the body at the end, on rank 0
    if status == "finished" and sim.distributed:  # the last frame: every rank its piece
        _write_frame(sim, case, frames, **_final_frame_fields(observers))
        body = _body_for_report(sim, observers)
    velocity = (_point_velocity(sim) if status == "finished" and not sim.distributed
                else None)  # one process's last frame
    sim.release_work_arrays()  # the analysis below does not need them beside its temporaries
    if status == "failed":  # the state in memory is the broken one: use the last good one
        _, mp, _, _, _ = load_checkpoint(run_dir)
    else:  # the whole body in one process; the ranks' observers reduced over their own
        mp = None if sim.distributed else sim.material_points
    totals["peak_rss_mb_per_rank"] = ranks.gather(_peak_rss_mb())
    if not ranks.is_root:  # rank 0 writes the end of the run
        return {"status": status, "rank": ranks.rank}
    end = RunEnd(status=status, material_points=mp, out=out)
    entries = [observer.finish(sim, end) for observer in observers]
    if status == "finished" and not sim.distributed:
        _write_frame(sim, case, frames, velocity=velocity, material_points=mp,
                     **_final_frame_fields(observers))
        body = _body_for_report(sim, observers)
    summary = _summarise(sim, case, config, out, status, error, totals, entries, body)
    if status == "failed":
        raise SimulationError(error.rsplit(" (", 1)[0], step=sim.step_count, time=sim.time)
    return summary


def _peak_rss_mb() -> float | None:
    """The peak resident memory of this process so far [MB] (None where it is not known)."""
    try:
        import resource
    except ImportError:
        return None
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def _progress_bar(enabled: bool, t_end: float, t_start: float):
    from tqdm import tqdm
    return tqdm(total=t_end, initial=t_start, disable=not enabled, unit="s", unit_scale=True,
                bar_format="{l_bar}{bar}| t = {n:.3g}/{total:.3g} s [{elapsed}<{remaining}] {postfix}")


def _point_velocity(sim: Simulation) -> np.ndarray:
    return interpolate_to_points(sim.shape, sim.nodes.v)


def _body_for_report(sim: Simulation, observers) -> report.BodyView | None:
    """What the report draws of the body at the end of a finished run (``report.BodyView``):
    the points' positions, volumes, failed and discarded flags and their fragments, labelled
    by the observers for the last frame (or here, where none does), in global order on rank 0
    (every rank calls it; None on the others, and for a case without fracture, whose report
    draws none)."""
    if sim.problem.erosion is None:
        return None
    mp = sim.material_points
    labels = _final_frame_fields(observers).get("fragment_id")
    if labels is None:
        labels = body_fragments(sim).labels
    fields = (mp.x, mp.volume, np.asarray(labels), mp.failed, mp.discarded)
    if sim.distributed:
        fields = tuple(sim.partition.gather_to_root(field) for field in fields)
        if not sim.ranks.is_root:
            return None
    return report.BodyView(*fields, sim.time)


def _final_frame_fields(observers) -> dict:
    """The per-point fields the observers add to the last frame (``final_frame_fields``)."""
    fields = {}
    for observer in observers:
        fields.update(getattr(observer, "final_frame_fields", {}))
    return fields


def _write_frame(sim: Simulation, case, frames: FrameWriter, velocity=None,
                 material_points=None, **extra_fields) -> None:
    """A frame of the current state, written by every rank: each its own points' piece (one
    process: the whole frame), with the per-point ``extra_fields`` of those points. One
    process's last frame, written after the shape functions were released, is that of
    ``material_points``, with their ``velocity (M, 3)``."""
    mp = sim.material_points if material_points is None else material_points
    sim.whole_nodes()  # rank 0 writes every node
    if velocity is None:
        velocity = _point_velocity(sim)
    fields = material_point_fields(mp, velocity=velocity)
    fields.update(extra_fields)
    frames.write(sim.time, mp, fields, sim.nodes, node_fields(sim.nodes),
                 global_ids=sim.global_ids(np.arange(len(mp))))


def _checkpoint(sim: Simulation, run_dir: Path, accounting: RunAccounting, config: dict) -> None:
    """The state after the last step, with the run record: the configuration it was computed
    with and the run's accounting up to now. Every rank calls it: a distributed run's ranks
    save their own points (with their ids in the body, from which any number of ranks resumes
    it), rank 0 the nodes, the scalars and the manifest; one process ``checkpoint.npz``. Each
    form removes the other's (the run was resumed on another number of ranks)."""
    record = {"config": config, **accounting.totals()}
    sim.whole_nodes()  # rank 0 saves every node
    mp = sim.material_points
    state = {"nodes": sim.nodes, "material_points": mp, "time": sim.time,
             "step": sim.step_count, "extra": {**sim.solver_state(), RUN_RECORD: record}}
    if sim.distributed:
        save_distributed_checkpoint(run_dir, sim.ranks,
                                    global_ids=sim.global_ids(np.arange(len(mp))), **state)
    else:
        save_checkpoint(run_dir / CHECKPOINT, **state)
        remove_distributed_checkpoint(run_dir)


def _summarise(sim, case, config, out, status, error, totals, entries, body=None) -> dict:
    """summary.json: the status, the entries of the case's observers (``entries[0]`` is the
    energy balance's), the case's own entries, the run's size and cost, the reference values and
    every parameter; then the report (``body``: :func:`_body_for_report`'s)."""
    from .cases import get_case

    n_points = sim.n_points
    wall = totals["wall_time_s"]
    payloads = _payload_per_step(sim, totals)  # the rank that moved most is the run's figure
    observed = {}
    for entry in entries[1:]:
        observed.update(entry)
    summary = {
        "status": status, "error": error, **observed, **entries[0], **case.summary,
        "n_nodes": len(sim.nodes), "n_material_points": n_points,
        "n_steps": sim.step_count, "t_end_s": sim.time, "wall_time_s": wall,
        "mp_steps_per_s": n_points * sim.step_count / wall if wall > 0 else None,
        "threads": sim.threads, "omp_proc_bind": proc_bind(), "mpi_ranks": sim.ranks.size,
        "mpi_payload_bytes_per_step": None if payloads is None else max(payloads),
        **_ghosts_per_step(sim, totals),
        "mpi_rebalances": sim.rebalances,
        "mpi_rebalanced_points": sim.rebalanced_points,
        "peak_rss_mb_per_rank": totals.get("peak_rss_mb_per_rank"),
        "pyotm_version": __version__,
        **kernel_build(),
        "phase_seconds": totals["phase_seconds"],
        "neighbour_list_builds": totals["neighbour_list_builds"],
        "neighbour_list_checks": totals["neighbour_list_checks"],
        "epsilon_list_builds": totals["epsilon_list_builds"],
        "neighbour_list_partial_builds": totals["neighbour_list_partial_builds"],
        "per_mpi_rank": _per_rank_entries(sim, totals),
        "reference": case.reference, "parameters": {"config": config, **case.parameters},
    }
    with atomic_write(out / SUMMARY, "w") as handle:
        json.dump(_finite_or_none(summary), handle, indent=2, default=_json_default,
                  allow_nan=False)
    report.make_report(out, body)
    log.info("run %s: %s", status, get_case(config["case"]["name"]).headline_text(summary))
    return summary


def _payload_per_step(sim, totals) -> list[float] | None:
    """Every rank's bytes of the steps' collectives per step, since the run's start or resume
    (None on one rank or before a step)."""
    payload = totals.get("mpi_payload_bytes_per_rank")
    if sim.ranks.size == 1 or not sim.steps_here or not payload:
        return None
    return [moved / sim.steps_here for moved in payload]


def _ghosts_per_rank(sim, totals) -> dict[str, list[float]] | None:
    """Every rank's mean numbers of ghost nodes (the forward after lines 2-3) and ghost points
    (eq. 3) a step, since the run's start or resume (None on one rank or before a step)."""
    ghosts = totals.get("mpi_ghosts_per_rank")
    if sim.ranks.size == 1 or not sim.steps_here or not ghosts:
        return None
    return {f"mpi_ghost_{kind}_per_step": [g[k] / sim.steps_here for g in ghosts]
            for k, kind in enumerate(("nodes", "points"))}


def _ghosts_per_step(sim, totals) -> dict:
    """The halo of the run: the largest over the ranks of their mean ghosts a step."""
    ghosts = _ghosts_per_rank(sim, totals)
    names = ("mpi_ghost_nodes_per_step", "mpi_ghost_points_per_step")
    return {name: None if ghosts is None else max(ghosts[name]) for name in names}


def _per_rank_entries(sim, totals) -> dict | None:
    """``per_mpi_rank`` of summary.json: every rank's wall and phase times, list counters,
    payload and ghosts per step, in rank order (pyotm/accounting.py; the peak memory of each
    rank is ``peak_rss_mb_per_rank``); None on one rank."""
    own = totals.get("per_mpi_rank")
    if own is None:
        return None
    return {**own, "mpi_payload_bytes_per_step": _payload_per_step(sim, totals),
            **(_ghosts_per_rank(sim, totals) or {})}


def _summarise_failed_rank(sim, case, config, observers, run_dir: Path, error: str,
                           totals: dict) -> None:
    """summary.json of a distributed run that failed on this rank, and its report, written by it
    before it ends every rank (the others wait in a collective and cannot be reached): the
    status, the error, the rank, where the run stopped, its parameters and the entries of its
    observers (:func:`_failed_rank_entries`). A rank that cannot write them says so in the log
    and ends the run all the same."""
    summary = {
        "status": "failed", "error": error, "failed_on_mpi_rank": sim.ranks.rank,
        "n_nodes": len(sim.nodes), "n_material_points": sim.n_points,
        "n_steps": sim.step_count, "t_end_s": sim.time, "wall_time_s": totals["wall_time_s"],
        "threads": sim.threads, "omp_proc_bind": proc_bind(), "mpi_ranks": sim.ranks.size,
        "pyotm_version": __version__,
        **kernel_build(),
        "reference": case.reference, "parameters": {"config": config, **case.parameters},
    }
    try:
        with contextlib.ExitStack() as stack:
            if not sim.ranks.is_root:  # rank 0 has the run directory open; the others record
                stack.enter_context(RunDirectory(run_dir, lock=False))  # the files in its manifest
            entries = _failed_rank_entries(sim, observers, run_dir)
            summary = {**summary, **entries, **case.summary} if entries else summary
            with atomic_write(run_dir / SUMMARY, "w") as handle:
                json.dump(_finite_or_none(summary), handle, indent=2, default=_json_default,
                          allow_nan=False)
            try:
                report.make_report(run_dir)
            except Exception as problem:  # noqa: BLE001 - the ranks must still be ended
                log.error("the report of the failed run could not be made: %s: %s",
                          type(problem).__name__, problem)
    except (OSError, TypeError, ValueError, UserError) as problem:
        log.error("the summary of the failed run could not be written: %s", problem)


def _failed_rank_entries(sim, observers, run_dir: Path) -> dict:
    """The observers' entries of a distributed run that failed on this rank, as one process
    makes them: from the last good checkpoint, the whole body read from its pieces, and the
    tables in the run directory (rank 0's, flushed at every row: the same rows as this rank's,
    every row a sum over the ranks made alike on each). Empty, with the reason in the log,
    where they cannot be made: the rank must go on to end the run whatever went wrong here."""
    try:
        _, body, _, _, _ = load_checkpoint(run_dir)
        end = RunEnd(status="failed", material_points=body, out=run_dir)
        entries = [observer.finish(sim, end) for observer in observers]
    except Exception as problem:  # noqa: BLE001 - whatever it is, the ranks must still be ended
        log.error("the observers' entries of the failed run could not be made: %s: %s",
                  type(problem).__name__, problem)
        return {}
    observed = {}
    for entry in entries[1:]:
        observed.update(entry)
    return {**observed, **entries[0]}


def _finite_or_none(value):
    """``value`` with every NaN or infinite float replaced by None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, (float, np.floating)) and not np.isfinite(value):
        return None
    return value


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")
