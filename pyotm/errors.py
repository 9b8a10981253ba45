"""Exceptions with a meaning for the command line.

``UserError``: bad input (a case file, an option, a run directory); the CLI reports its message in
one line, without a traceback.  ``SimulationError``: the simulation itself broke down (NaN state,
inverted material points, ``det F <= 0``); it is a bug or an unstable time step, so the traceback
matters.
"""


class UserError(Exception):
    """Bad input: report ``str(error)`` in one line, without a traceback."""


class SimulationError(RuntimeError):
    """The state became unphysical (NaN, inverted material point): stop the run."""
