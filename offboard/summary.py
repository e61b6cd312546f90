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
from dataclasses import dataclass
from typing import Any

from offboard.record import CSV_COLUMNS, FlightRecord, Row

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


@dataclass(frozen=True)
class VerdictLimits:
    """When a flight that ran its plan to the end still did not fly it (README, "Verdicts").

    Over the tracking phase: the error at its end (mean of the last
    :data:`CONVERGED_WINDOW_S`) above ``max_ss_err_m``; the mass
    estimate at a projection bound (within 0.5 %) more than ``max_pinned_share`` of the
    time; the rate command at its clip more than ``max_clip_share`` of the time (a limit
    cycle the clip hides); the vehicle's mean height above its start below
    ``min_height_ratio`` of the reference's (it never left the ground)."""

    max_ss_err_m: float = 0.1
    max_pinned_share: float = 0.5
    max_clip_share: float = 0.05
    min_height_ratio: float = 0.5


CONVERGED_WINDOW_S = 2.0  # the end of tracking the convergence verdict looks at

_C = {name: i for i, name in enumerate(CSV_COLUMNS)}
_T, _Z, _ZD, _ERR = _C["t_s"], _C["z_m"], _C["zd_m"], _C["err_m"]
_ROLL, _PITCH, _P, _Q, _R = (_C[k] for k in ("roll_rad", "pitch_rad", "p_rad_s", "q_rad_s",
                                            "r_rad_s"))
_THRUST, _WX, _WY = _C["thrust_n"], _C["wx_cmd_rad_s"], _C["wy_cmd_rad_s"]
_M_HAT, _M_TRUE = _C["m_hat_kg"], _C["m_true_kg"]


class FlightStats:
    """Streaming statistics of one flight's logged rows (see the module docstring).

    ``m_bounds_kg``: the mission's mass range (pinned estimate); ``rate_clip_rad_s``: the
    rate command's clip (None: no clip); ``ground_z_m``: the start ground's NED z (None
    offline: no ground, no height criterion)."""

    def __init__(self, *, m_bounds_kg: tuple[float, float] | None = None,
                 rate_clip_rad_s: float | None = None, ground_z_m: float | None = None,
                 steady_window_s: float = 10.0, conv_threshold_m: float = 0.1) -> None:
        self.window_s, self.conv_m = steady_window_s, conv_threshold_m
        self.m_bounds, self.clip, self.ground_z = m_bounds_kg, rate_clip_rad_s, ground_z_m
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
        self.pinned = 0
        self.clipped = 0
        self.tilt2 = 0.0
        self.rate2 = 0.0
        self.height = 0.0
        self.ref_height = 0.0
        self.max_height = -math.inf
        self._window: deque[tuple[float, float]] = deque()
        self._conv_t: float | None = 0.0
        self._bad = False
        self._last_err = math.nan
        self.latency_ms = Quantiles()
        self.horizon_ms = Quantiles()

    def add(self, row: Row, phase: int = TRACK, latency_ms: float = math.nan,
            horizon_ms: float = math.nan) -> None:
        """One logged row (:data:`~offboard.record.CSV_COLUMNS` order; ``phase`` a
        :data:`PHASE_CODES` value)."""
        t_s, err_m, thrust_n = row[_T], row[_ERR], row[_THRUST]
        self.rows += 1
        if self.t_first is None:
            self.t_first = t_s
        self.t_last = t_s
        if thrust_n == thrust_n and abs(thrust_n) != math.inf:
            if self.thrust_max is None or thrust_n > self.thrust_max:
                self.thrust_max = thrust_n
            if self.thrust_min is None or thrust_n < self.thrust_min:
                self.thrust_min = thrust_n
        self.m_true_last = row[_M_TRUE]
        self.latency_ms.add(latency_ms)
        self.horizon_ms.add(horizon_ms)
        if phase != TRACK:
            return
        self.track_rows += 1
        if self.track_t0 is None:
            self.track_t0 = t_s
        self.track_t1 = t_s
        m_hat = self.track_m_hat = row[_M_HAT]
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
        if self.m_bounds is not None and (m_hat >= self.m_bounds[1] * 0.995
                                          or m_hat <= self.m_bounds[0] * 1.005):
            self.pinned += 1
        if self.clip is not None and max(abs(row[_WX]), abs(row[_WY])) >= self.clip * 0.999:
            self.clipped += 1
        c = math.cos(row[_ROLL]) * math.cos(row[_PITCH])
        self.tilt2 += math.acos(max(-1.0, min(1.0, c))) ** 2
        self.rate2 += row[_P] ** 2 + row[_Q] ** 2 + row[_R] ** 2
        if self.ground_z is not None:
            h = self.ground_z - row[_Z]
            self.height += h
            self.ref_height += self.ground_z - row[_ZD]
            if h > self.max_height:
                self.max_height = h

    def summary(self) -> dict[str, Any]:
        """The error, attitude, thrust and estimate fields of ``summary.json``."""
        s: dict[str, Any] = {"duration_s": 0.0 if self.t_last is None
                             else round(self.t_last - (self.t_first or 0.0), 6)}
        s["max_thrust_n"], s["min_thrust_n"] = self.thrust_max, self.thrust_min
        s["m_true_final_kg"] = self.m_true_last
        n = self.track_rows
        if not n:
            return s
        errs = [e for _, e in self._window]
        s.update({
            "track_duration_s": (self.track_t1 or 0.0) - (self.track_t0 or 0.0),
            "ss_mean_err_m": sum(errs) / len(errs),
            "ss_max_err_m": max(errs),
            "end_mean_err_m": _mean_since(self._window, (self.track_t1 or 0.0)
                                          - CONVERGED_WINDOW_S),
            "max_err_m": self.track_max_err,
            "t_conv_s": self._conv_t if self._last_err < self.conv_m else None,
            "m_hat_final_kg": self.track_m_hat,
            "tilt_rms_deg": math.degrees(math.sqrt(self.tilt2 / n)),
            "body_rate_rms_rad_s": math.sqrt(self.rate2 / n),
            "m_hat_pinned_share": self.pinned / n if self.m_bounds is not None else None,
            "rate_clip_share": self.clipped / n if self.clip is not None else None,
        })
        if self.ground_z is not None:
            s["mean_height_m"] = self.height / n
            s["mean_ref_height_m"] = self.ref_height / n
            s["max_height_m"] = self.max_height
        return s


def _mean_since(window: deque[tuple[float, float]], t0_s: float) -> float:
    tail = [e for t, e in window if t >= t0_s]
    return sum(tail) / len(tail) if tail else math.nan


def expected_offset_m(params: Any) -> float:
    """The steady error the law itself predicts: its hover offset (``docs/controller.md``,
    "Hover offset and bias compensation"), 0 with bias compensation on."""
    return 0.0 if params.bias_compensation else float(params.steady_offset_m())


def verdict(s: dict[str, Any], limits: VerdictLimits, offset_m: float = 0.0) -> list[str]:
    """Why a flight that ran its plan did not fly it (empty: it did); see
    :class:`VerdictLimits`. ``s`` is :meth:`FlightStats.summary`'s output; ``offset_m``
    the steady error the law predicts (:func:`expected_offset_m`), allowed on top of
    ``max_ss_err_m``."""
    if "ss_mean_err_m" not in s:
        return ["no tracking phase was flown"]
    out = []
    ref_h = s.get("mean_ref_height_m")
    if ref_h is not None and ref_h > 0.2 and s["mean_height_m"] < limits.min_height_ratio * ref_h:
        out.append(f"the vehicle never left the ground: mean height {s['mean_height_m']:.2f} m "
                   f"(max {s['max_height_m']:.2f} m) while the reference flew at "
                   f"{ref_h:.2f} m")
    lim = limits.max_ss_err_m + offset_m
    if not s["end_mean_err_m"] <= lim:
        out.append(f"the tracking error did not converge: {s['end_mean_err_m']:.3f} m mean over "
                   f"the last {CONVERGED_WINDOW_S:g} s of tracking (limit {lim:.3g} m = "
                   f"{limits.max_ss_err_m:g} + the law's hover offset {offset_m:.3g}; last 10 s: "
                   f"{s['ss_mean_err_m']:.3f} m)")
    pin = s.get("m_hat_pinned_share")
    if pin is not None and pin > limits.max_pinned_share:
        out.append(f"m_hat sat at a projection bound {100 * pin:.0f} % of the tracking time "
                   f"(limit {100 * limits.max_pinned_share:.0f} %): the mass range or the "
                   f"thrust scale is wrong")
    clip = s.get("rate_clip_share")
    if clip is not None and clip > limits.max_clip_share:
        out.append(f"the rate command sat at its clip {100 * clip:.0f} % of the tracking time "
                   f"(limit {100 * limits.max_clip_share:.0f} %): a limit cycle "
                   f"(tilt RMS {s['tilt_rms_deg']:.1f} deg)")
    return out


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
                   thrust_clips: int, exit_reason: str,
                   limits: VerdictLimits | None = None, offset_m: float = 0.0
                   ) -> dict[str, Any]:
    """The summary of one flight, the same for ``run``, ``simulate``, ``demo`` and ``repro``.

    A flight whose plan ran to the end (``exit_reason`` "completed...") but that fails the
    :func:`verdict` gets ``exit_reason`` "not flown as planned: ..." and ``flown: false``."""
    s = stats.summary()
    failures = verdict(s, limits or VerdictLimits(), offset_m)
    if exit_reason.startswith("completed") and failures:
        exit_reason = "not flown as planned: " + "; ".join(failures)
    s.update({"duration_planned_s": duration_planned_s, "controller_rate_hz": rate_hz,
              "output": output, "thrust_clips": thrust_clips, "exit_reason": exit_reason,
              "verdict_failures": failures, "flown": not failures,
              "expected_offset_m": offset_m})
    s.update(thrust_verdict(s["max_thrust_n"], bound_paper_n, bound_rigorous_n))
    return s


def summarize(rec: FlightRecord, duration_s: float, rate_hz: float, output: str,
              bound_paper: float, bound_rigorous: float, thrust_clips: int, exit_reason: str,
              *, m_bounds_kg: tuple[float, float] | None = None,
              rate_clip_rad_s: float | None = None,
              limits: VerdictLimits | None = None, offset_m: float = 0.0) -> dict[str, Any]:
    """:func:`flight_summary` of a whole record (the offline simulator's: every row is
    tracking unless it has a ``phase`` column)."""
    c = rec.columns
    stats = FlightStats(m_bounds_kg=m_bounds_kg, rate_clip_rad_s=rate_clip_rad_s)
    phases = c.get("phase") or [TRACK] * len(c["t_s"])
    for row, ph in zip(zip(*(c[k] for k in CSV_COLUMNS)), phases):
        stats.add(row, int(ph))
    return flight_summary(stats, duration_planned_s=duration_s, rate_hz=rate_hz, output=output,
                          bound_paper_n=bound_paper, bound_rigorous_n=bound_rigorous,
                          thrust_clips=thrust_clips, exit_reason=exit_reason, limits=limits,
                          offset_m=offset_m)
