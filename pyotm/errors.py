"""Exceptions that the command line reports in one line, without a traceback."""


class UserError(Exception):
    """Bad input: an option, a parameter, a file. The message names the problem."""


class SimulationError(RuntimeError):
    """The simulation cannot go on (NaN, an inverted material point, a lost neighbourhood).

    ``step``, ``time`` and ``point`` say where; the state is left as it was at the failing step.
    """

    def __init__(self, message: str, *, step: int, time: float, point: int | None = None):
        where = f"step {step}, t = {time:.6e} s" + ("" if point is None else f", material point {point}")
        super().__init__(f"{message} ({where})")
        self.step, self.time, self.point = step, time, point
