"""The one flight summary: every field defined once, computed as the rows stream.

``run``, ``simulate``, ``demo`` and ``repro`` all build their ``summary.json`` from
:class:`FlightStats` (and, where the SITL wrote a truth log, :func:`score_against_truth`):

* the **steady-state window** is the last ``steady_window_s`` (10 s) of the *tracking*
  phase; ``ss_mean_err_m`` / ``ss_max_err_m`` are the error norm over it, ``max_err_m``
  the largest error while tracking, ``t_conv_s`` the time since tracking began after which
  the error stayed below ``conv_threshold_m`` (None if it ended above);
* thrust statistics cover every row with a command; ``m_hat_final_kg`` is the estimate on
  the last tracking row.

Memory is bounded: the window is a deque of the last 10 s, quantiles come from
:class:`Quantiles` (log-spaced bins, 1 % resolution). Pure: no clock, no files.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from typing import Any

PHASE_CODES = {"hold_start": 0, "takeoff": 1, "track": 2, "descend": 3, "idle": -1}
TRACK = PHASE_CODES["track"]


class Quantiles:
    """Streaming quantiles of non-negative samples: zeros exactly, positive values in
    log-spaced bins of 1 % relative width between ``lo`` and ``hi`` (values outside are
    clamped into the end bins)."""

    def __init__(self, lo: float = 1e-4, hi: float = 1e5, rel: float = 0.01) -> None:
        self.lo, self._k = lo, 1.0 / math.log1p(rel)
        self._n_bins = int(math.log(hi / lo) * self._k) + 1
        self._counts: dict[int, int] = {}
        self.n = 0
        self._zeros = 0
        self.max: float | None = None

    def add(self, x: float) -> None:
        """Count one sample (NaN is ignored)."""
        if math.isnan(x):
            return
        self.n += 1
        if self.max is None or x > self.max:
            self.max = x
        if x <= 0.0:
            self._zeros += 1
            return
        i = 0 if x <= self.lo else min(self._n_bins - 1, int(math.log(x / self.lo) * self._k))
        self._counts[i] = self._counts.get(i, 0) + 1

    def quantile(self, q: float) -> float | None:
        """The q-quantile (bin centre), or None without samples."""
        if not self.n:
            return None
        rank = min(self.n - 1, int(q * self.n))
        seen = self._zeros
        if seen > rank:
            return 0.0
        for i in sorted(self._counts):
            seen += self._counts[i]
            if seen > rank:
                return self.lo * math.exp((i + 0.5) / self._k)
        return self.max


class FlightStats:
    """Streaming statistics of one flight's logged rows (see the module docstring)."""

    def __init__(self, steady_window_s: float = 10.0, conv_threshold_m: float = 0.1) -> None:
        self.window_s, self.conv_m = steady_window_s, conv_threshold_m
        self.rows = 0
        self.t_first: float | None = None
        self.t_last: float | None = None
        self.thrust_max: float | None = None
        self.thrust_min: float | None = None
        self.m_true_last = math.nan
        self.track_rows = 0
        self.track_t0: float | None = None
        self.track_t1: float | None = None
        self.track_max_err = -math.inf
        self.track_m_hat = math.nan
        self._window: deque[tuple[float, float]] = deque()
        self._conv_t: float | None = 0.0
        self._bad = False
        self._last_err = math.nan
        self.latency_ms = Quantiles()
        self.horizon_ms = Quantiles()

    def add(self, t_s: float, phase: int, err_m: float, thrust_n: float, m_hat_kg: float,
            m_true_kg: float = math.nan, latency_ms: float = math.nan,
            horizon_ms: float = math.nan) -> None:
        """One logged row (``phase`` a :data:`PHASE_CODES` value)."""
        self.rows += 1
        if self.t_first is None:
            self.t_first = t_s
        self.t_last = t_s
        if thrust_n == thrust_n and abs(thrust_n) != math.inf:
            if self.thrust_max is None or thrust_n > self.thrust_max:
                self.thrust_max = thrust_n
            if self.thrust_min is None or thrust_n < self.thrust_min:
                self.thrust_min = thrust_n
        self.m_true_last = m_true_kg
        self.latency_ms.add(latency_ms)
        self.horizon_ms.add(horizon_ms)
        if phase != TRACK:
            return
        self.track_rows += 1
        if self.track_t0 is None:
            self.track_t0 = t_s
        self.track_t1 = t_s
        self.track_m_hat = m_hat_kg
        if err_m > self.track_max_err:
            self.track_max_err = err_m
        w = self._window
        w.append((t_s, err_m))
        while w[0][0] < t_s - self.window_s:
            w.popleft()
        if err_m >= self.conv_m:
            self._bad = True
        elif self._bad:
            self._bad = False
            self._conv_t = t_s - self.track_t0
        self._last_err = err_m

    def summary(self) -> dict[str, Any]:
        """The error, thrust and estimate fields of ``summary.json``."""
        s: dict[str, Any] = {"duration_s": 0.0 if self.t_last is None
                             else round(self.t_last - (self.t_first or 0.0), 6)}
        s["max_thrust_n"], s["min_thrust_n"] = self.thrust_max, self.thrust_min
        s["m_true_final_kg"] = self.m_true_last
        if not self.track_rows:
            return s
        errs = [e for _, e in self._window]
        s.update({
            "track_duration_s": (self.track_t1 or 0.0) - (self.track_t0 or 0.0),
            "ss_mean_err_m": sum(errs) / len(errs),
            "ss_max_err_m": max(errs),
            "max_err_m": self.track_max_err,
            "t_conv_s": self._conv_t if self._last_err < self.conv_m else None,
            "m_hat_final_kg": self.track_m_hat,
        })
        return s


def thrust_verdict(max_thrust_n: float | None, bound_paper_n: float,
                   bound_rigorous_n: float) -> dict[str, Any]:
    """The bounds beside the peak thrust, and whether the peak stayed under each."""
    have = max_thrust_n is not None
    return {
        "thrust_bound_paper_n": bound_paper_n,
        "thrust_bound_rigorous_n": bound_rigorous_n,
        "thrust_within_paper_bound": have and max_thrust_n <= bound_paper_n,  # type: ignore[operator]
        "thrust_within_rigorous_bound": have and max_thrust_n <= bound_rigorous_n,  # type: ignore[operator]
    }


def true_mass_at(truth: dict[str, list[float]], times: list[float]) -> list[float]:
    """The truth log's mass at each time (last sample at or before it)."""
    tt, mm = truth.get("t_s", []), truth.get("mass_kg", [])
    out = []
    for t in times:
        i = bisect.bisect_right(tt, t + 1e-9) - 1
        out.append(mm[i] if 0 <= i < len(mm) else math.nan)
    return out


def mass_phases(t: list[float], err: list[float], m_hat: list[float], m_true: list[float],
                edges: list[float], end_window_s: float = 5.0) -> list[dict[str, Any]]:
    """Per mass phase ``[edges[i], edges[i+1])``: the true mass, the peak and mean error,
    the mean error over the phase's last ``end_window_s`` and ``m_hat`` at its end."""
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        idx = [i for i, tt in enumerate(t) if a <= tt < b]
        if not idx:
            continue
        e = [err[i] for i in idx]
        tail = [err[i] for i in idx if t[i] >= b - end_window_s] or e
        out.append({"from_s": a, "to_s": b, "m_true_kg": m_true[idx[-1]],
                    "max_err_m": max(e), "mean_err_m": sum(e) / len(e),
                    "end_mean_err_m": sum(tail) / len(tail), "m_hat_end_kg": m_hat[idx[-1]]})
    return out


def score_against_truth(cols: dict[str, list[float]], truth: dict[str, list[float]]
                        ) -> dict[str, Any]:
    """Score a flight (``flight.csv`` columns) against the SITL's truth log: the error of
    the true position against the reference over the same steady window, the error per
    mass phase, and ``m_hat`` against the true mass at the end of tracking."""
    t = cols.get("t_s", [])
    tt = truth.get("t_s", [])
    if not t or not tt or "phase" not in cols:
        return {}
    track = [i for i, ph in enumerate(cols["phase"]) if ph == TRACK]
    if not track:
        return {}
    m_true = true_mass_at(truth, t)
    t0, t1 = t[track[0]], t[track[-1]]
    mm = truth["mass_kg"]
    steps = [(tt[i], mm[i]) for i in range(1, len(mm)) if mm[i] != mm[i - 1]]
    edges = [t0] + [ts for ts, _ in steps if t0 < ts < t1] + [t1 + 1e-9]
    tr_t = [t[i] for i in track]
    windows = mass_phases(tr_t, [cols["err_m"][i] for i in track],
                          [cols["m_hat_kg"][i] for i in track], [m_true[i] for i in track],
                          edges)
    res: dict[str, Any] = {
        "mass_steps": [{"t_s": ts, "mass_kg": m} for ts, m in steps],
        "phases": windows,
        "max_err_after_steps_m": max((w["max_err_m"] for w in windows[1:]), default=None),
    }
    if all(k in truth for k in ("x_m", "y_m", "z_m")):
        tx, ty, tz = truth["x_m"], truth["y_m"], truth["z_m"]
        ss = []
        for i in track:
            if t[i] < t1 - 10.0:
                continue
            k = bisect.bisect_right(tt, t[i] + 1e-9) - 1
            if k < 0:
                continue
            ss.append(math.dist((tx[k], ty[k], tz[k]),
                                (cols["xd_m"][i], cols["yd_m"][i], cols["zd_m"][i])))
        if ss:
            res["truth_ss_mean_err_m"] = sum(ss) / len(ss)
            res["truth_ss_max_err_m"] = max(ss)
    i_end = track[-1]
    m_hat, m_end = cols["m_hat_kg"][i_end], m_true[i_end]
    res.update({"m_hat_final_kg": m_hat, "m_true_final_kg": m_end,
                "m_hat_rel_err": (m_hat - m_end) / m_end if m_end else None})
    return res


def flight_summary(stats: FlightStats, *, duration_planned_s: float, rate_hz: float,
                   output: str, bound_paper_n: float, bound_rigorous_n: float,
                   thrust_clips: int, exit_reason: str) -> dict[str, Any]:
    """The summary of one flight, the same for ``run``, ``simulate``, ``demo`` and ``repro``."""
    s = stats.summary()
    s.update({"duration_planned_s": duration_planned_s, "controller_rate_hz": rate_hz,
              "output": output, "thrust_clips": thrust_clips, "exit_reason": exit_reason})
    s.update(thrust_verdict(s["max_thrust_n"], bound_paper_n, bound_rigorous_n))
    return s
