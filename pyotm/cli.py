"""Command line: ``pyotm run cap``, ``pyotm run --resume DIR``, ``pyotm report DIR``.

Bad input (an unknown option or parameter, a value out of range, a config file that does not
parse, an existing output directory without ``--overwrite``) is reported in one line and exits
with status 2; a simulation that breaks down (NaN, inverted material point) exits with status 3
after keeping its last good checkpoint and frames.
"""

from __future__ import annotations

import argparse
import sys
import warnings

from . import config as configuration
from .errors import SimulationError, UserError

CASES = ("cap",)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pyotm", description="OTM simulation of dynamic "
                                     "fracture and fragmentation with eigenerosion")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a case (or resume a run)")
    run.add_argument("case", nargs="?", choices=CASES, help="the case to run")
    add_run_options(run)
    report = sub.add_parser("report", help="plots and a text report of a run directory")
    report.add_argument("run_dir", help="a finished or partial run directory")
    return parser


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``pyotm run`` and ``examples/run_cap.py``."""
    parser.add_argument("--config", metavar="FILE.toml", help="configuration file (see docs/config.md)")
    parser.add_argument("--resolution", choices=("tiny", "default", "fine", "paper"),
                        help="resolution preset (default: default)")
    parser.add_argument("--spacing", type=float, metavar="MM", help="in-plane node spacing [mm] "
                        "(with --layers, instead of a preset)")
    parser.add_argument("--layers", type=int, help="layers of elements through the thickness")
    parser.add_argument("--drive", choices=("calibrated", "paper-literal"), help="drive mode")
    parser.add_argument("--t-end", type=float, metavar="US", help="simulated time [µs] (default 40)")
    parser.add_argument("--frames", type=int, help="number of VTK frames (default 20)")
    parser.add_argument("--threads", type=int, help="OpenMP threads (default: OMP_NUM_THREADS)")
    parser.add_argument("--out", default="runs/cap", help="run directory (default runs/cap)")
    parser.add_argument("--overwrite", action="store_true", help="replace pyotm's outputs in --out")
    parser.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its checkpoint")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


#: option, attribute, unit, check, valid range
_OPTION_RANGES = (("--t-end", "t_end", "µs", lambda v: v > 0, "> 0"),
                  ("--spacing", "spacing", "mm", lambda v: v > 0, "> 0"),
                  ("--layers", "layers", "", lambda v: v >= 1, ">= 1"),
                  ("--frames", "frames", "", lambda v: v >= 1, ">= 1"),
                  ("--threads", "threads", "", lambda v: v >= 1, ">= 1"))


def check_options(args) -> None:
    """Range checks of the numeric options, in the units the user typed."""
    for option, attribute, unit, ok, valid in _OPTION_RANGES:
        value = getattr(args, attribute)
        if value is not None and not ok(value):
            raise UserError(f"{option} {value:g} {unit}".rstrip() + f" is not valid: it must be {valid}")


def config_from_args(args) -> dict:
    """The effective configuration: defaults, then --config, then the command-line options."""
    check_options(args)
    c = configuration.load_toml(args.config) if args.config else configuration.defaults()
    overrides: dict[str, dict] = {}

    def put(section, key, value):
        if value is not None:
            overrides.setdefault(section, {})[key] = value

    put("resolution", "preset", args.resolution)
    put("resolution", "spacing_m", None if args.spacing is None else args.spacing * 1e-3)
    put("resolution", "layers", args.layers)
    put("drive", "mode", args.drive)
    put("run", "t_end_s", None if args.t_end is None else args.t_end * 1e-6)
    put("run", "frames", args.frames)
    put("run", "threads", args.threads)
    c = configuration.merge(c, overrides, "command line")
    if (c["resolution"]["spacing_m"] is None) != (c["resolution"]["layers"] is None):
        raise UserError("give --spacing and --layers together (or neither, for a preset)")
    return configuration.validate(c)


def run_from_args(args) -> dict:
    from .cases import cap_problem
    from .run import run_case

    c = config_from_args(args)
    if args.resume:
        return run_case(c, cap_problem.build, args.resume, resume=True, progress=not args.quiet)
    return run_case(c, cap_problem.build, args.out, overwrite=args.overwrite, progress=not args.quiet)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    warnings.simplefilter("always", UserWarning)
    try:
        if args.command == "report":
            from .report import make_report
            print(make_report(args.run_dir).read_text(), end="")
            return 0
        if args.case is None and not args.resume:
            raise UserError("name a case (pyotm run cap) or --resume DIR")
        summary = run_from_args(args)
    except UserError as error:
        print(f"pyotm: error: {error}", file=sys.stderr)
        return 2
    except SimulationError as error:
        print(f"pyotm: the simulation stopped: {error}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("pyotm: interrupted; resume with --resume", file=sys.stderr)
        return 130
    out = args.resume or args.out
    v_mid = summary["v_mid_final_m_per_s"]
    print(f"done: {summary['n_steps']} steps, t = {summary['t_end_s'] * 1e6:.2f} µs, "
          f"witness velocity {'n/a' if v_mid is None else f'{v_mid:.0f} m/s'}"
          f"{' (witness ring eroded)' if summary['witness_eroded'] else ''}, "
          f"{summary['n_fragments']} fragments, eroded mass {summary['eroded_mass_fraction']:.1%}; "
          f"outputs in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
