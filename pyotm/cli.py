"""Command line: ``pyotm run NAME`` (a case of the registry, :mod:`pyotm.cases`), ``pyotm cases``
(the cases, one line each), ``pyotm run --resume DIR``, ``pyotm report DIR``.

Bad input (an unknown option or parameter, a value out of range, a config file that does not
parse, an existing output directory without ``--overwrite``, a run too large for the memory) and
a file that cannot be written (disk full, read-only) are reported in one line and exit with
status 2; a simulation that breaks down (NaN, inverted material point) exits with status 3 after
keeping its last good checkpoint and frames.  Ctrl-C and SIGTERM stop the run after the step in
progress, with a checkpoint (exit status 130 and 143); a file size limit (``ulimit -f``) fails
the write that crosses it instead of killing the process (SIGXFSZ is ignored).
"""

from __future__ import annotations

import argparse
import re
import signal
import sys
import tomllib
import warnings
from contextlib import nullcontext
from pathlib import Path

from . import config as configuration
from .errors import SimulationError, UserError


def default_out(case: str) -> str:
    """The run directory of a case when --out is not given."""
    return f"runs/{case}"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pyotm", description="OTM simulation of dynamic "
                                     "fracture and fragmentation with eigenerosion")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a case (or resume a run)")
    run.add_argument("case", nargs="?", help="the case to run (pyotm cases lists them)")
    add_run_options(run)
    sub.add_parser("cases", help="list the cases, one line each")
    report = sub.add_parser("report", help="plots and a text report of a run directory")
    report.add_argument("run_dir", help="a finished or partial run directory")
    return parser


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """Options of ``pyotm run`` and of the ``examples/run_*.py`` scripts; those a case lacks
    (``--layers``, ``--drive`` outside the cap) are refused in one line naming the parameter."""
    parser.add_argument("--config", metavar="FILE.toml", help="configuration file (see docs/config.md)")
    parser.add_argument("--resolution", help="resolution preset: tiny, default, fine (and the "
                        "cap's paper); default: default")
    parser.add_argument("--spacing", type=float, metavar="MM", help="node spacing [mm] instead "
                        "of a preset (the cap: in-plane, with --layers)")
    parser.add_argument("--layers", type=int, help="the cap: layers of elements through the "
                        "thickness")
    parser.add_argument("--drive", choices=("calibrated", "paper-literal"), help="the cap: "
                        "drive mode")
    parser.add_argument("--t-end", type=float, metavar="US", help="simulated time [µs] (default: "
                        "the case's); with --resume, a later end continues the run")
    parser.add_argument("--frames", type=int, help="number of VTK frames (default 20); with "
                        "--resume, over the whole continued run")
    parser.add_argument("--threads", type=int, help="OpenMP threads (default: OMP_NUM_THREADS)")
    parser.add_argument("--out", help="run directory (default runs/NAME)")
    parser.add_argument("--overwrite", action="store_true", help="replace the files pyotm wrote "
                        "in --out (it keeps every other file)")
    parser.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its checkpoint")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


#: option -> (section, key, unit the user types, factor from SI to that unit)
_OPTIONS = {"--t-end": ("run", "t_end_s", "µs", 1e6), "--spacing": ("resolution", "spacing_m", "mm", 1e3),
            "--layers": ("resolution", "layers", "", 1), "--frames": ("run", "frames", "", 1),
            "--threads": ("run", "threads", "", 1)}
#: the options that a resume takes (the rest is recorded in the run directory)
_RESUME_OPTIONS = ("--t-end", "--frames", "--threads")
_SI_UNIT = {"s": "t_end_s", "m": "spacing_m"}


def _attribute(option: str) -> str:
    return option[2:].replace("-", "_")


def _option_values(args) -> dict:
    """{(section, key): SI value} of the numeric options given on the command line."""
    values = {}
    for option, (section, key, _, factor) in _OPTIONS.items():
        value = getattr(args, _attribute(option))
        if value is not None:
            values[(section, key)] = value / factor if factor != 1 else value
    return values


def _as_option(error: configuration.ParameterError, given: dict) -> UserError:
    """The shared validator's error about a value typed as an option, in that option's units."""
    for option, (section, key, unit, factor) in _OPTIONS.items():
        if (section, key) == (error.section, error.key) and (section, key) in given:
            value = error.value * factor if factor != 1 else error.value
            requirement = error.requirement
            if unit:  # the bounds in the requirement, from SI into the option's unit
                si = "s" if key.endswith("_s") else "m"
                requirement = re.sub(rf"(-?\d+(?:\.\d*)?(?:e[-+]?\d+)?) {si}\b",
                                     lambda m: f"{float(m[1]) * factor:g} {unit}", requirement)
            shown = f"{value:g}" if isinstance(value, float) else str(value)
            return UserError(f"{option} {shown} {unit}".rstrip() + f" is not valid: it must be "
                             f"{requirement}")
    return error


def config_from_args(args, case: str | None = None) -> dict:
    """The effective configuration of ``case`` (default ``args.case``): its defaults, then
    --config, then the command-line options."""
    case = case or args.case
    given = _option_values(args)
    c = configuration.load_toml(args.config, case) if args.config else configuration.defaults(case)
    overrides: dict[str, dict] = {}

    def put(section, key, value):
        if value is not None:
            overrides.setdefault(section, {})[key] = value

    put("resolution", "preset", args.resolution)
    put("drive", "mode", args.drive)
    for (section, key), value in given.items():
        put(section, key, value)
    try:
        c = configuration.merge(c, overrides, "command line")
        res = c.get("resolution", {})
        if "layers" in res and (res.get("spacing_m") is None) != (res["layers"] is None):
            raise UserError("give --spacing and --layers together (or neither, for a preset)")
        return configuration.validate(c)
    except configuration.ParameterError as error:
        raise _as_option(error, given) from None


def _check_resume_options(args) -> None:
    if args.case is not None:
        raise UserError(f"--resume continues the case recorded in {args.resume}; leave out "
                        f"'{args.case}'")
    for option in ("--config", "--resolution", "--spacing", "--layers", "--drive", "--out",
                   "--overwrite"):
        value = getattr(args, _attribute(option))
        if value not in (None, False):
            raise UserError(f"{option} cannot be used with --resume: the run's configuration is "
                            f"recorded in {args.resume}/config.toml; a resume takes only "
                            f"{', '.join(_RESUME_OPTIONS)} and --quiet")


def run_from_args(args, ranks=None) -> dict:
    from .cases import get_case
    from .run import run_case

    if args.resume:
        _check_resume_options(args)
        given = _option_values(args)
        try:
            return run_case(None, None, args.resume, resume=True, progress=not args.quiet,
                            resume_overrides={key: value for (_, key), value in given.items()},
                            ranks=ranks)
        except configuration.ParameterError as error:
            raise _as_option(error, given) from None
    definition = get_case(args.case)
    c = config_from_args(args, definition.name)
    return run_case(c, definition.build, args.out or default_out(definition.name),
                    overwrite=args.overwrite, progress=not args.quiet,
                    estimate_size=definition.estimate_size, ranks=ranks)


def list_cases() -> str:
    """``pyotm cases``: one line per registered case."""
    from .cases import case_names, get_case

    names = case_names()
    width = max(len(n) for n in names)
    return "".join(f"{n:<{width}}  {get_case(n).description}\n" for n in names)


def _one_line(text) -> str:
    return " ".join(str(text).split("\n")).replace("\r", " ")


def _terminate(number, frame):
    from .run import Interrupted

    raise Interrupted("SIGTERM", None)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    warnings.simplefilter("always", UserWarning)
    previous = {}
    if _in_main_thread():
        # SIGTERM stops like Ctrl-C; a file size limit (ulimit -f) fails the write that
        # crosses it instead of killing the process
        previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, _terminate)
        previous[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        return _main(args)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def _abort_ranks(ranks, rank: int, error: Exception) -> None:
    """An error that no rank expects (a defect) on one rank of a distributed run: it says so
    in one line, then its traceback, and MPI_Abort ends every rank (the others may wait for it
    in a collective, and would wait for ever). ``ranks``: the run's, or None before it has
    them."""
    import traceback

    from .distributed import Ranks

    print(f"pyotm: internal error on MPI rank {rank}: {type(error).__name__}: "
          f"{_one_line(error)}; ending every rank", file=sys.stderr)
    traceback.print_exception(error, file=sys.stderr)
    sys.stderr.flush()
    (ranks or Ranks.of_launch()).abort(1)


def _in_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _requested_threads(args) -> int | None:
    """The OpenMP threads a ``pyotm run`` asks for, read before the kernels load: --threads,
    else ``[run] threads`` of the recorded (resume) or given (--config) configuration. Files
    that cannot be read give ``None`` here; the run itself reports them."""
    if args.threads is not None:
        return args.threads
    path = Path(args.resume) / "config.toml" if args.resume else args.config
    if path is None:
        return None
    try:
        threads = tomllib.loads(Path(path).read_text()).get("run", {}).get("threads")
    except (OSError, UnicodeError, tomllib.TOMLDecodeError, AttributeError):
        return None
    return threads if isinstance(threads, int) and not isinstance(threads, bool) else None


def _main(args) -> int:
    from .binding import pinned_if_alone
    from .launch import launched_ranks
    from .output.rundir import output_error

    # the kernels load here, pinned to the cores where the run has them to itself (binding.py)
    with pinned_if_alone(_requested_threads(args)) if args.command == "run" else nullcontext():
        from .run import Interrupted

    out = ranks = None
    size, rank = launched_ranks()  # under mpiexec only rank 0 speaks; every rank exits alike
    speak = rank == 0
    try:
        if args.command == "cases":
            if speak:
                print(list_cases(), end="")
            return 0
        if args.command == "run":
            from .distributed import Ranks
            ranks = Ranks.of_launch()
            out = args.resume or args.out or (default_out(args.case) if args.case else None)
        else:
            out = args.run_dir
        if args.command == "report":
            if size > 1:
                raise UserError("pyotm report runs on one process: start it without mpiexec")
            from .report import make_report
            print(make_report(args.run_dir).read_text(), end="")
            return 0
        if args.case is None and not args.resume:
            raise UserError("name a case (pyotm run cap; pyotm cases lists them) or --resume DIR")
        summary = run_from_args(args, ranks)
    except UserError as error:
        if speak:
            print(f"pyotm: error: {_one_line(error)}", file=sys.stderr)
        return 2
    except OSError as error:
        if speak:
            print(f"pyotm: error: {_one_line(output_error(error))}", file=sys.stderr)
        return 2
    except SimulationError as error:
        if speak:
            print(f"pyotm: the simulation stopped: {_one_line(error)}", file=sys.stderr)
        return 3
    except Interrupted as stop:
        where = (f" at t = {stop.time * 1e6:.3f} µs (step {stop.step}); checkpoint written"
                 if stop.checkpointed else "; the last checkpoint is kept")
        resume = f"; resume with: pyotm run --resume {out}" if args.command == "run" else ""
        if speak:
            print(f"pyotm: stopped by {stop.signal_name}{where}{resume}", file=sys.stderr)
        return 128 + signal.Signals[stop.signal_name].value
    except KeyboardInterrupt:
        resume = f"; resume with: pyotm run --resume {out}" if args.command == "run" else ""
        if speak:
            print(f"pyotm: interrupted; the last checkpoint is kept{resume}", file=sys.stderr)
        return 130
    except Exception as error:
        if size == 1:
            raise
        _abort_ranks(ranks, rank, error)
    if not speak:  # rank 0 reports the run
        return 0
    if summary.get("resumed") == "already finished":
        print(f"pyotm: the run in {out} is already finished at t = "
              f"{summary['t_end_s'] * 1e6:.2f} µs: nothing to do (--t-end with a later time "
              f"continues it)")
        return 0
    from .cases import get_case

    headline = get_case(summary["parameters"]["config"]["case"]["name"]).headline_text(summary)
    print(f"done: {summary['n_steps']} steps, t = {summary['t_end_s'] * 1e6:.2f} µs, "
          f"{headline}; outputs in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
