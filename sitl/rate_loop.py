"""A PX4-like body-rate controller: the inner loop the autopilot closes.

Library half of PX4's split (``mc_rate_control``): one ``update`` call with the
measured rate, the setpoint and ``dt``; no messages, no parameters, no clock.
Per axis, in angular acceleration units scaled by the autopilot's inertia
estimate to torque::

    tau = J_ap * (kp e + i - kd d(rate)/dt + ff rate_sp),   e = rate_sp - rate
    i  += ki e dt, clamped to +-int_lim

The integrator is reset while disarmed or landed, and a non-finite output is
replaced by zero (both as PX4 does).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from offboard.types import Vec3


@dataclass(frozen=True, slots=True)
class RateLoopParams:
    """Gains per axis (roll, pitch, yaw); units 1/s, 1/s^2, 1 and rad/s^2."""

    kp: Vec3 = (60.0, 60.0, 30.0)
    ki: Vec3 = (100.0, 100.0, 30.0)
    kd: Vec3 = (0.0, 0.0, 0.0)
    ff: Vec3 = (0.0, 0.0, 0.0)
    int_lim: Vec3 = (10.0, 10.0, 5.0)
    j_ap_kg_m2: Vec3 = (6.5e-4, 6.5e-4, 1.3e-3)


@dataclass(slots=True)
class RateLoop:
    """Stateful PID on body rates -> body torques (N m)."""

    params: RateLoopParams = field(default_factory=RateLoopParams)
    integ: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    prev_rate: list[float] | None = None

    def reset(self) -> None:
        """Zero the integrator and the derivative memory."""
        self.integ = [0.0, 0.0, 0.0]
        self.prev_rate = None

    def update(self, rate: Sequence[float], rate_sp: Sequence[float], dt_s: float,
               active: bool = True) -> Vec3:
        """Torque (N m) for the measured ``rate`` and setpoint ``rate_sp`` (3 components
        each: a plant state's ``s[OMEGA]`` slice will do)."""
        p = self.params
        if not active:
            self.reset()
            return (0.0, 0.0, 0.0)
        prev = self.prev_rate
        use_d = prev is not None and dt_s > 0.0
        integ = self.integ
        out = []
        for i in (0, 1, 2):  # kept as a loop over the three axes: same arithmetic per axis
            r = rate[i]
            e = rate_sp[i] - r
            d = (r - prev[i]) / dt_s if use_d else 0.0  # type: ignore[index]
            ii = integ[i] + p.ki[i] * e * dt_s
            lim = p.int_lim[i]
            ii = lim if ii > lim else (-lim if ii < -lim else ii)
            integ[i] = ii
            u = p.j_ap_kg_m2[i] * (p.kp[i] * e + ii - p.kd[i] * d + p.ff[i] * rate_sp[i])
            out.append(u if math.isfinite(u) else 0.0)
        self.prev_rate = [rate[0], rate[1], rate[2]]
        return (out[0], out[1], out[2])
