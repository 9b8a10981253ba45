"""What the benchmarks that restart the cap from a run's checkpoint share."""

import argparse
from pathlib import Path


def restored_cap_arguments(doc: str, steps: int) -> argparse.Namespace:
    """``--dir`` (a cap run directory with a checkpoint), ``--steps`` and ``--threads``."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--dir", required=True, help="a cap run directory with a checkpoint")
    parser.add_argument("--steps", type=int, default=steps)
    parser.add_argument("--threads", type=int, default=None)
    return parser.parse_args()


def restored_cap(run_dir, threads=None):
    """A Simulation of the cap of ``run_dir`` (its config.toml) restored from its checkpoint."""
    from pyotm import config as configuration
    from pyotm.cases.cap import problem as cap_problem
    from pyotm.output.checkpoint import load_checkpoint
    from pyotm.solver import Simulation

    out = Path(run_dir)
    config = configuration.validate(configuration.load_toml(out / "config.toml"))
    sim = Simulation(cap_problem.build(config).problem, threads=threads)
    sim.restore(*load_checkpoint(out / "checkpoint.npz"))
    return sim
