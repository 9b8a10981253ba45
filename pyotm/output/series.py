"""Time series as CSV files, one row per record, readable while the run goes on.

Column names carry their units (``t_s``, ``v_m_per_s``, ``E_kin_J``); the first column is the
time.  Every row is flushed as it is written, so a killed run leaves every finished row.  Numbers
are written with ``repr`` (17 significant digits), so they read back bit for bit.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from pyotm.errors import UserError
from pyotm.output.rundir import atomic_write, output_error, record_output


class CsvSeries:
    """Append-only CSV time series ``path`` with header ``columns`` (time first).

    A new series truncates ``path`` and writes the header.  ``resume_from=t`` (restart after a
    checkpoint at time t) instead keeps the existing file's rows with time <= t, drops the later
    ones (written after the checkpoint by the run that died), and appends after them; the existing
    header must equal ``columns``.
    """

    def __init__(self, path, columns: Sequence[str], resume_from: float | None = None):
        self.path = Path(path)
        self.columns = list(columns)
        if not self.columns or len(set(self.columns)) != len(self.columns):
            raise ValueError(f"columns={self.columns!r}; expected distinct names, time first")
        record_output(self.path)
        if resume_from is None:
            self._file = open(self.path, "w", newline="", encoding="utf-8")
            csv.writer(self._file).writerow(self.columns)
            self._file.flush()
        else:
            self._truncate_after(resume_from)
            self._file = open(self.path, "a", newline="", encoding="utf-8")
        self._writer = csv.writer(self._file)

    def _truncate_after(self, time: float) -> None:
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError as exc:
            raise UserError(f"cannot resume time series '{self.path}': file not found") from exc
        rows = list(csv.reader(io.StringIO(_complete_lines(text))))
        if not rows or rows[0] != self.columns:
            raise UserError(f"cannot resume time series '{self.path}': its header "
                            f"{rows[0] if rows else []} is not {self.columns}")
        # a row cut short by a kill (fewer fields, or an unparsable time) is dropped too
        kept = [r for r in rows[1:] if len(r) == len(self.columns) and _time_le(r[0], time)]
        with atomic_write(self.path, "w", newline="", encoding="utf-8") as f:
            csv.writer(f).writerows([self.columns, *kept])

    def append(self, row: Mapping[str, float] | Sequence[float]) -> None:
        """Write one row, given as a mapping column -> value or a sequence in column order."""
        if isinstance(row, Mapping):
            if set(row) != set(self.columns):
                raise ValueError(f"row has columns {sorted(row)}; expected {self.columns}")
            row = [row[c] for c in self.columns]
        elif len(row) != len(self.columns):
            raise ValueError(f"row has {len(row)} values; expected {len(self.columns)} "
                             f"({self.columns})")
        try:
            self._writer.writerow([_format(v) for v in row])
            self._file.flush()
        except OSError as error:
            raise output_error(error, self.path) from None

    def close(self) -> None:
        try:
            self._file.close()
        except OSError:  # the row that could not be flushed has been reported by append
            pass

    def __enter__(self) -> CsvSeries:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _format(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return repr(float(value))


def _time_le(text: str, time: float) -> bool:
    try:
        return float(text) <= time
    except ValueError:
        return False


def read_csv_series(path) -> dict[str, np.ndarray]:
    """Columns of a CSV series as float64 arrays, keyed by column name.

    A last row cut short (no line end: what a killed run or a full disk leaves) is left out; any
    other malformed row raises ``UserError`` naming the file and the line.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
        rows = list(csv.reader(io.StringIO(_complete_lines(text))))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"cannot read time series '{path}': {exc}") from None
    if not rows or not rows[0]:
        raise UserError(f"time series '{path}' is empty (no header)")
    header, body = rows[0], rows[1:]
    for line, row in enumerate(body, start=2):
        if not _complete(row, len(header)):
            raise UserError(f"time series '{path}', line {line}: {len(row)} values "
                            f"{row[:4]}{'...' if len(row) > 4 else ''} for the {len(header)} "
                            f"columns {header}")
    values = np.array(body, dtype=np.float64).reshape(len(body), len(header))
    return {name: values[:, i].copy() for i, name in enumerate(header)}


def _complete_lines(text: str) -> str:
    """``text`` without a last line that has no line end (a row cut short); a header alone
    keeps its line."""
    if text.endswith("\n") or "\n" not in text:
        return text
    return text[: text.rindex("\n") + 1]


def _complete(row: list[str], width: int) -> bool:
    if len(row) != width:
        return False
    try:
        [float(v) for v in row]
    except ValueError:
        return False
    return True
