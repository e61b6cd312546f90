"""``offboard plot DIR``: the figures of a flight directory (live or offline).

Reads ``flight.csv`` (a truncated file is fine: only complete rows are used)
and, when present, the SITL's truth log (``truth.csv``) for the true mass.
"""

from __future__ import annotations

import bisect
import math
from pathlib import Path

from offboard import plots
from offboard.log import read_csv


def true_mass_at(truth: dict[str, list[float]], times: list[float]) -> list[float]:
    """The truth log's mass at each time (last sample at or before it)."""
    tt, mm = truth.get("t_s", []), truth.get("mass_kg", [])
    out = []
    for t in times:
        i = bisect.bisect_right(tt, t + 1e-9) - 1
        out.append(mm[i] if 0 <= i < len(mm) else math.nan)
    return out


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
    bounds = []
    bp = [x for x in cols.get("thrust_bound_paper_n", []) if math.isfinite(x)]
    br = [x for x in cols.get("thrust_bound_rigorous_n", []) if math.isfinite(x)]
    if bp:
        bounds.append(("(28), max along the flight", max(bp)))
    if br:
        bounds.append(("rigorous bound, max along the flight", max(br)))
    out.append(plots.thrust([("T", t, cols["thrust_n"])], bounds, d / "thrust.png"))
    out.append(plots.estimates(t, cols, d / "estimates.png"))
    lat = [x for x in cols.get("latency_ms", []) if math.isfinite(x)]
    if lat:
        out.append(plots.latency_histogram(lat, d / "latency.png"))
    return out
