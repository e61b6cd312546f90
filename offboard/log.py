"""Flight log writer and reader: ``flight.csv`` and ``summary.json``.

The reader tolerates a truncated file (a killed process leaves a partial last
line): it keeps every complete row and drops the rest.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, TextIO


class CsvLogWriter:
    """Append rows to a CSV file with a fixed header; ``flush()`` pushes them to disk."""

    def __init__(self, path: str | Path, columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        self._f: TextIO = open(self.path, "w", buffering=1 << 16)  # noqa: SIM115
        self._f.write(",".join(self.columns) + "\n")
        self._f.flush()
        self.rows = 0

    def write(self, row: Sequence[Any]) -> None:
        """Write one row (values in column order); floats round-trip exactly (repr)."""
        self._f.write(",".join(map(repr, row)) + "\n")
        self.rows += 1

    def flush(self, fsync: bool = False) -> None:
        """Flush to the OS (and to disk with ``fsync``)."""
        self._f.flush()
        if fsync:
            os.fsync(self._f.fileno())

    def close(self) -> None:
        """Flush and close."""
        if not self._f.closed:
            self._f.flush()
            self._f.close()


def write_csv(path: str | Path, columns: dict[str, list[Any]], every: int = 1) -> int:
    """Write column lists to CSV, keeping every ``every``-th row. Returns rows written."""
    names = list(columns)
    n = len(columns[names[0]]) if names else 0
    w = CsvLogWriter(path, names)
    cols = [columns[c] for c in names]
    idx: Iterable[int] = range(0, n, max(1, every))
    last = n - 1
    wrote_last = False
    for i in idx:
        w.write([c[i] for c in cols])
        wrote_last = i == last
    if n and not wrote_last:
        w.write([c[last] for c in cols])
    w.close()
    return w.rows


def read_csv(path: str | Path) -> dict[str, list[float]]:
    """Read a flight CSV into float columns; a truncated last line is dropped."""
    text = Path(path).read_text()
    lines = text.split("\n")
    if not lines or not lines[0]:
        raise ValueError(f"{path}: empty log")
    header = lines[0].split(",")
    out: dict[str, list[float]] = {h: [] for h in header}
    complete = lines[1:-1] if not text.endswith("\n") else lines[1:]
    for line in complete:
        if not line:
            continue
        parts = line.split(",")
        if len(parts) != len(header):
            continue
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            continue
        for h, v in zip(header, vals):
            out[h].append(v)
    return out


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def write_json(path: str | Path, data: dict[str, Any]) -> None:
    """Write JSON atomically (temp file + rename), non-finite floats made explicit."""
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(_clean(data), indent=2, sort_keys=False) + "\n")
    os.replace(tmp, p)
