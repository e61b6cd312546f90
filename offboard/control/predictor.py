"""Latency compensation for rate output: predict the state over the link's round trip.

A setpoint computed from a state stamped ``t`` acts on the vehicle about one round
trip ``H`` later (state up the link, setpoint down it). Over a networked link
(``H`` of tens of milliseconds) that dead time destabilises the attitude part of
the rate-output law: its rate command feeds back the thrust direction with a gain
of about ``g / delta`` and the measured body rate with about ``tau_ff g / delta``
(see ``docs/faults.md``). This module predicts, from the state and the setpoints
already sent, the state at ``t + H``, and the controller is evaluated there (a
Smith-predictor-like step; the controller itself is unchanged).

Model over the horizon (the paper's (1)-(2) with the inner rate loop assumed to
track): ``R' = R S(w_cmd)``, ``v' = g u3 + b_hat - (T_cmd / m_hat) R u3``,
``p' = v``, ``w = w_cmd``. The setpoints that act in ``[t, t + H)`` are those sent
for the states stamped in ``[t - H, t)``, each held for its tick, shifted by ``H``.
Pure: no clock, no I/O; ``H`` is given by the caller (the runner measures it).

:class:`VelocityBias` (``link.velocity_bias_tau_s``) corrects the state before that: the
autopilot's velocity made consistent with its own position.
"""

from __future__ import annotations

import math
from collections import deque

from offboard.types import Mat3, Vec3, VehicleState


class LatencyPredictor:
    """Remembers the rate setpoints sent and predicts the state ``horizon_s`` ahead."""

    def __init__(self, g_m_s2: float, rate_tau_s: float = 0.04,
                 max_horizon_s: float = 0.25) -> None:
        self.g = g_m_s2
        self.rate_tau_s = rate_tau_s
        self.max_horizon_s = max_horizon_s
        self._sent: deque[tuple[float, float, Vec3]] = deque()  # (state t, thrust N, w_cmd)

    def record(self, t_s: float, thrust_n: float, omega_frd_rad_s: Vec3) -> None:
        """The setpoint sent for the state stamped ``t_s``."""
        self._sent.append((t_s, thrust_n, omega_frd_rad_s))
        old = t_s - self.max_horizon_s
        while self._sent and self._sent[0][0] < old:
            self._sent.popleft()

    def predict(self, st: VehicleState, horizon_s: float, m_hat_kg: float,
                b_hat_m_s2: Vec3) -> VehicleState:
        """The state at ``st.t_s + horizon_s`` (``st`` itself for a horizon <= 0)."""
        h = min(horizon_s, self.max_horizon_s)
        if not h > 0.0 or not self._sent:
            return st
        t0 = st.t_s - h
        segs = []
        for x in reversed(self._sent):  # newest first; stop at the window's start
            if x[0] < t0:
                break
            if x[0] < st.t_s:
                segs.append(x)
        segs.reverse()
        if not segs:
            segs = [self._sent[-1]]
        px, py, pz = st.pos_ned_m
        vx, vy, vz = st.vel_ned_m_s
        r = st.rot_body_to_ned
        bx, by, bz = b_hat_m_s2
        inv_m = 1.0 / m_hat_kg
        g = self.g
        w = st.omega_frd_rad_s
        # each setpoint acts from (its state time + h) until the next one's; the window
        # starts at st.t_s (the first one stands in for any older one still acting)
        end = st.t_s + h
        starts = [max(x[0] + h, st.t_s) for x in segs] + [end]
        starts[0] = st.t_s
        wx, wy, wz = w
        tau_w = self.rate_tau_s
        for i, (_, thrust, wc) in enumerate(segs):
            dt = starts[i + 1] - starts[i]
            if dt <= 0.0:
                continue
            # the rate loop: first order towards the setpoint, time constant rate_tau_s
            f = math.exp(-dt / tau_w) if tau_w > 0.0 else 0.0
            mw = tau_w / dt * (1.0 - f)  # weight of the start value in the segment's mean
            cx, cy, cz = wc
            nx, ny, nz = cx + (wx - cx) * f, cy + (wy - cy) * f, cz + (wz - cz) * f
            wm = (cx + (wx - cx) * mw, cy + (wy - cy) * mw, cz + (wz - cz) * mw)
            k = -thrust * inv_m
            # velocity and position: midpoint in the attitude over the segment
            rm = _rotate(r, wm, 0.5 * dt)
            ax, ay, az = k * rm[2] + bx, k * rm[5] + by, k * rm[8] + g + bz
            px += vx * dt + 0.5 * ax * dt * dt
            py += vy * dt + 0.5 * ay * dt * dt
            pz += vz * dt + 0.5 * az * dt * dt
            vx, vy, vz = vx + ax * dt, vy + ay * dt, vz + az * dt
            r = _rotate(r, wm, dt)
            wx, wy, wz = nx, ny, nz
        w = (wx, wy, wz)
        return VehicleState(end, (px, py, pz), (vx, vy, vz), r, w)


def _rotate(r: Mat3 | tuple[float, ...], w: Vec3, dt: float) -> Mat3:
    """``R exp(S(w) dt)`` (Rodrigues), body rates ``w`` held for ``dt``."""
    ax, ay, az = w[0] * dt, w[1] * dt, w[2] * dt
    th2 = ax * ax + ay * ay + az * az
    if th2 < 1e-12:
        s, c = 1.0, 0.5  # sin(th)/th, (1 - cos th)/th^2 near 0
    else:
        th = math.sqrt(th2)
        s, c = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    # E = I + s K + c K^2, K = S(a)
    e00 = 1.0 - c * (ay * ay + az * az)
    e11 = 1.0 - c * (ax * ax + az * az)
    e22 = 1.0 - c * (ax * ax + ay * ay)
    e01, e10 = -s * az + c * ax * ay, s * az + c * ax * ay
    e02, e20 = s * ay + c * ax * az, -s * ay + c * ax * az
    e12, e21 = -s * ax + c * ay * az, s * ax + c * ay * az
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = r
    return (r0 * e00 + r1 * e10 + r2 * e20, r0 * e01 + r1 * e11 + r2 * e21,
            r0 * e02 + r1 * e12 + r2 * e22,
            r3 * e00 + r4 * e10 + r5 * e20, r3 * e01 + r4 * e11 + r5 * e21,
            r3 * e02 + r4 * e12 + r5 * e22,
            r6 * e00 + r7 * e10 + r8 * e20, r6 * e01 + r7 * e11 + r8 * e21,
            r6 * e02 + r7 * e12 + r8 * e22)


class VelocityBias:
    """``link.velocity_bias_tau_s``: the velocity made consistent with the position.

    Autopilots' estimators hold their position to GNSS but not their velocity: PX4's EKF2 on
    SIH reports a velocity 0.2-0.3 m/s off the rate of its own position for seconds at a time,
    ArduCopter's EKF3 on its SITL a steady 2.3 cm/s (``docs/real-sitl.md``). A soft position
    loop turns a velocity bias ``c`` into a position error of about ``c (2 / w_pos)``: 0.4 m
    and 6.5 cm there.

    A second-order complementary filter estimates that bias from the position: ``p_hat`` follows
    ``v_meas + c_hat`` and is pulled to the measured position, ``c_hat`` integrates what is left::

        e = p - p_hat,   p_hat' = v_meas + c_hat + (2 / tau) e,   c_hat' = e / tau^2

    (both poles at ``1 / tau``). The velocity used is ``v_meas + c_hat``: the autopilot's velocity
    above ``1 / tau``, its position's rate below. A state whose velocity is the rate of its
    position leaves ``c_hat`` at zero.

    The times are the states' own (vehicle clock).
    """

    def __init__(self, tau_s: float, max_bias_m_s: float = 1.0) -> None:
        if not tau_s > 0.0:
            raise ValueError(f"tau_s must be > 0, got {tau_s}")
        self.tau_s = tau_s
        self.max_bias_m_s = max_bias_m_s
        self.bias_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
        self._pos_hat_ned_m: Vec3 | None = None
        self._t_s: float | None = None

    @classmethod
    def make(cls, tau_s: float | None) -> VelocityBias | None:
        """The filter for ``link.velocity_bias_tau_s``; None when it is null (off)."""
        return None if tau_s is None else cls(tau_s)

    def reset(self) -> None:
        """Forget the bias and the position estimate."""
        self.bias_ned_m_s = (0.0, 0.0, 0.0)
        self._pos_hat_ned_m = None
        self._t_s = None

    def update(self, st: VehicleState) -> VehicleState:
        """Take one state (time order), return it with the velocity corrected by the bias."""
        if self._pos_hat_ned_m is None or self._t_s is None:  # the first state
            self._pos_hat_ned_m, self._t_s = st.pos_ned_m, st.t_s
            return self.apply(st)
        dt = st.t_s - self._t_s
        if dt <= 0.0:  # not newer: nothing to integrate
            return self.apply(st)
        # a gap longer than tau is not integrated across: the filter restarts from here
        self._t_s = st.t_s
        if dt > self.tau_s:
            self._pos_hat_ned_m = st.pos_ned_m
            return self.apply(st)
        k1, k2, lim = 2.0 / self.tau_s, 1.0 / (self.tau_s * self.tau_s), self.max_bias_m_s
        ph, c = [], []
        for p, p_hat, v, b in zip(st.pos_ned_m, self._pos_hat_ned_m, st.vel_ned_m_s,
                                  self.bias_ned_m_s):
            e = p - p_hat
            ph.append(p_hat + dt * (v + b + k1 * e))
            c.append(min(max(b + dt * k2 * e, -lim), lim))
        self._pos_hat_ned_m = (ph[0], ph[1], ph[2])
        self.bias_ned_m_s = (c[0], c[1], c[2])
        return self.apply(st)

    def apply(self, st: VehicleState) -> VehicleState:
        """``st`` with the current bias added to its velocity."""
        v, c = st.vel_ned_m_s, self.bias_ned_m_s
        return st._replace(vel_ned_m_s=(v[0] + c[0], v[1] + c[1], v[2] + c[2]))
