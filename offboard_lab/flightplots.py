"""``offboard plot DIR``: the figures of a flight directory (live or offline).

Reads ``flight.csv`` (a truncated file is fine: only complete rows are used)
and, when present, the SITL's truth log (``truth.csv``) for the true mass.
"""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path

from offboard.log import read_csv
from offboard.summary import true_mass_at
from offboard_lab import plots


def write_plots(flight_dir: str | Path) -> list[Path]:
    """Write the PNGs of one flight; returns their paths."""
    d = Path(flight_dir)
    cols = read_csv(d / "flight.csv")
    t = cols.get("t_s", [])
    if not t:
        raise ValueError(f"{d / 'flight.csv'}: no complete rows to plot")
    truth_file = d / "truth.csv"
    if truth_file.exists():
        truth = read_csv(truth_file)
        if truth.get("t_s"):
            cols["m_true_kg"] = true_mass_at(truth, t)
    out = [
        plots.top_view(cols, d / "top_view.png"),
        plots.error_norm([("flight", t, cols["err_m"])], d / "error.png"),
    ]
    out.append(plots.thrust([("T", t, cols["thrust_n"])], _bounds(d, cols), d / "thrust.png"))
    out.append(plots.estimates(t, cols, d / "estimates.png"))
    lat = [x for x in cols.get("latency_ms", []) if math.isfinite(x)]
    if lat:
        out.append(plots.latency_histogram(lat, d / "latency.png"))
    return out


def _bounds(d: Path, cols: dict[str, list[float]]) -> list[tuple[str, float]]:
    """The thrust bounds of the summary (over the planned flight), else the largest value
    each bound column took along the flight."""
    s: dict = {}
    with contextlib.suppress(OSError, ValueError):
        s = json.loads((d / "summary.json").read_text())
    out = []
    for key, label in (("thrust_bound_paper_n", "(28)"),
                       ("thrust_bound_rigorous_n", "rigorous bound")):
        v = s.get(key)
        if isinstance(v, (int, float)) and math.isfinite(v):
            out.append((label, float(v)))
            continue
        col = [x for x in cols.get(key, []) if math.isfinite(x)]
        if col:
            out.append((f"{label}, max along the flight", max(col)))
    return out
