"""``flight.csv`` as it is written, and the statistics streamed from the same rows.

Rows go to disk as they come (flushed at least every :data:`FLUSH_S`); nothing keeps
them in memory: the summary reads :class:`~offboard.summary.FlightStats`.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from offboard.log import CsvLogWriter
from offboard.record import CSV_COLUMNS, make_row
from offboard.summary import PHASE_CODES, FlightStats

LINK_COLUMNS = ("phase", "latency_ms", "dt_s", "horizon_ms")
FLUSH_S = 0.08
_ERR = CSV_COLUMNS.index("err_m")


class FlightLog:
    """The live flight's CSV writer and its streaming statistics."""

    def __init__(self, path: Path, stats: FlightStats) -> None:
        self.csv = CsvLogWriter(path, (*CSV_COLUMNS, *LINK_COLUMNS))
        self.stats = stats
        self.last_err_m = math.nan
        self._last_flush = time.monotonic()

    def write(self, st: Any, ref_pos: Any, cmd: Any, status: Any, phase: str,
              latency_ms: float, dt_s: float, horizon_ms: float) -> None:
        """One tick's row (``m_true`` is unknown to the app: NaN)."""
        code = PHASE_CODES.get(phase, -1)
        row = (*make_row(st, ref_pos, cmd, status, math.nan), code, latency_ms, dt_s,
               horizon_ms)
        self.last_err_m = row[_ERR]
        self.stats.add(row, code, latency_ms, horizon_ms)
        self.csv.write(row)

    def flush_due(self) -> bool:
        """Whether :data:`FLUSH_S` has passed since the last flush (then it counts as done)."""
        now = time.monotonic()
        if now - self._last_flush < FLUSH_S:
            return False
        self._last_flush = now
        self.csv.flush()
        return True

    def close(self) -> None:
        """Flush and close the file."""
        self.csv.close()
