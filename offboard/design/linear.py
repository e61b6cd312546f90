"""The closed loop linearised at an equilibrium: the pre-flight stability check's model.

One controller tick of the loop the companion flies, as a map ``x[k+1] = F(x[k])``:

* the controller itself (:meth:`BacksteppingController.evaluate`, the law of (9)-(22)
  as flown, estimates integrated by forward Euler at the controller rate);
* a zero-order hold at the controller rate, behind a transport delay ``latency_s`` (state
  sampled -> command acting), and the latency predictor when the mission uses one;
* the autopilot's rate loop (rate output) as a PID in angular-acceleration units,
  ``alpha_cmd = kp e + ki int(e) - kd w'``, ``e = w_cmd - w``, torque ``J_ap alpha_cmd``
  (P-only with ``kp = 1 / rate_loop_tau_s`` when only a time constant is known);
* the actuators as a first-order lag ``actuator_tau_s`` on thrust and torques (a rotor
  speed lag with thrust quadratic in speed is this lag to first order about hover);
* the rigid body (1)-(2) with the true mass and inertia, integrated by RK4 substeps.

The equilibrium is flying a reference of constant acceleration ``a_d`` (``a_d = 0``: hover;
the plan's peak acceleration: its most demanding point). In error coordinates (position
and velocity relative to the reference) that is a fixed point of ``F``: the thrust axis
along ``g e3 - a_d``, the mass estimates at the truth, ``b1_hat = -(delta / zeta) b3`` (the
pseudo-disturbance of the law's equilibrium, ``docs/design.md``), ``b2_hat = 0``, the inertia
estimates where they start. ``jacobian`` differentiates ``F`` there by central
differences; its eigenvalues inside the unit circle mean the sampled loop is locally
stable. Eigenvalues at 1 (the directions the estimates cannot tell apart at a fixed
point, e.g. mass against vertical disturbance) are reported apart as neutral.
Pure: numpy, no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from offboard.control.backstepping import BacksteppingController, ControllerParams
from offboard.control.predictor import LatencyPredictor
from offboard.types import RateCommand, Reference, Vec3, VehicleState

__all__ = [
    "Linearization",
    "LoopModel",
    "delay_margin_s",
    "equilibrium",
    "linearize",
    "tick_map",
]

NEUTRAL_TOL = 2e-6
"""Eigenvalues within this of 1 are neutral (estimates unobservable at the fixed point)."""


@dataclass(frozen=True)
class LoopModel:
    """What the loop is made of, beyond the controller's own parameters."""

    mass_kg: float
    j_kg_m2: Vec3
    rate_hz: float
    actuator_tau_s: float = 0.0
    rate_kp: float = 200.0  # 1/s
    rate_ki: float = 0.0  # 1/s^2
    rate_kd: float = 0.0  # 1 (on the measured rate's derivative)
    j_ap_kg_m2: Vec3 | None = None  # the rate loop's inertia (default: the true one)
    latency_s: float = 0.0
    predictor_horizon_s: float = 0.0  # 0: no latency predictor
    acc_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)  # the reference's (constant) acceleration
    g_m_s2: float = 9.8
    substeps: int = 4


@dataclass(frozen=True)
class Linearization:
    """Eigenvalues of the one-tick Jacobian at the equilibrium and what they mean."""

    eigenvalues: np.ndarray
    neutral: int  # eigenvalues at 1 (within NEUTRAL_TOL)
    rho: float  # spectral radius of the others
    n_states: int
    residual: float  # |F(x*) - x*|_inf: how good the equilibrium is
    rate_hz: float

    @property
    def stable(self) -> bool:
        return self.rho < 1.0

    @property
    def decay_s(self) -> float:
        """Time constant of the slowest non-neutral mode (inf when unstable)."""
        if self.rho >= 1.0 or self.rho <= 0.0:
            return math.inf if self.rho >= 1.0 else 0.0
        return -1.0 / (self.rate_hz * math.log(self.rho))


# ---- rotations (numpy, small) -------------------------------------------------------
def _hat(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _exp(phi: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(phi))
    k = _hat(phi)
    if th < 1e-9:
        return np.eye(3) + k + 0.5 * k @ k
    return np.eye(3) + math.sin(th) / th * k + (1.0 - math.cos(th)) / th**2 * k @ k


def _log(r: np.ndarray) -> np.ndarray:
    c = max(-1.0, min(1.0, 0.5 * (float(np.trace(r)) - 1.0)))
    th = math.acos(c)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if th < 1e-6:
        return 0.5 * v
    return th / (2.0 * math.sin(th)) * v


def _attitude(b3: np.ndarray) -> np.ndarray:
    """Body-to-NED rotation with body z along ``b3`` and heading north (yaw 0)."""
    b3 = b3 / np.linalg.norm(b3)
    n = np.array([1.0, 0.0, 0.0])
    b1 = n - b3 * float(b3 @ n)
    b1 /= np.linalg.norm(b1)
    b2 = np.cross(b3, b1)
    return np.column_stack([b1, b2, b3])


# ---- the map -------------------------------------------------------------------------
@dataclass(frozen=True)
class _Layout:
    n_act: int  # 4 actuator states (thrust, 3 torques) or 0 with no lag
    n_int: int  # 3 rate-loop integrators (rate output with ki > 0) or 0
    n_buf: int  # commands in flight
    delay_ticks: int  # N: whole ticks of delay
    delay_frac_s: float  # r: the rest

    @property
    def n(self) -> int:
        return 12 + self.n_act + self.n_int + 10 + 4 * self.n_buf


def _layout(m: LoopModel) -> _Layout:
    t = 1.0 / m.rate_hz
    n_ticks = int(math.floor(m.latency_s / t + 1e-9))
    frac = max(0.0, m.latency_s - n_ticks * t)
    if frac < 1e-9 * t:
        frac = 0.0
    n_buf = n_ticks + (1 if frac > 0.0 else 0)
    n_int = 3 if m.rate_ki > 0.0 else 0
    return _Layout(4 if m.actuator_tau_s > 0.0 else 0, n_int, n_buf, n_ticks, frac)


def equilibrium(p: ControllerParams, m: LoopModel) -> tuple[np.ndarray, np.ndarray]:
    """``(x*, R0)``: the fixed point of the tick map and the attitude it is taken about."""
    lay = _layout(m)
    g = m.g_m_s2
    ad = np.asarray(m.acc_ned_m_s2, float)
    f = np.array([0.0, 0.0, g]) - ad
    b3 = f / np.linalg.norm(f)
    r0 = _attitude(b3)
    thrust = m.mass_kg * float(np.linalg.norm(f))
    # z2 = -delta b3, sigma(z0) = delta b3 / zeta, z1 = z0 / k1 + zeta delta b3
    z0 = np.arctanh(p.delta * b3 / (p.zeta * p.sigma_max))
    z1 = z0 / p.k1 + p.zeta * p.delta * b3
    if p.bias_compensation and p.bias_axis == "thrust":
        e_p = z1 - np.asarray(p.offset_ned_m(m.acc_ned_m_s2))
    else:
        bias = p.steady_offset_m() if p.bias_compensation else 0.0
        e_p = z1 - np.array([0.0, 0.0, bias])
    x = np.zeros(lay.n)
    x[0:3] = e_p
    i = 12
    if lay.n_act:
        x[i] = thrust
        i += 4
    i += lay.n_int  # rate-loop integrators: zero
    est = list(p.initial_estimates())
    d = 1.0 / m.mass_kg
    b1 = np.zeros(3) if p.pseudo_ff else -(p.delta / p.zeta) * b3
    est[0:4] = [d, *b1]
    est[4:8] = [d, 0.0, 0.0, 0.0]
    x[i:i + 10] = est
    i += 10
    cmd0 = [thrust, 0.0, 0.0, 0.0]
    for _ in range(lay.n_buf):
        x[i:i + 4] = cmd0
        i += 4
    return x, r0


def tick_map(p: ControllerParams, m: LoopModel, r0: np.ndarray) -> Any:
    """``F``: one controller tick of the closed loop on state vectors, a batch at once
    (``F(X)`` with one state per row; a 1-d ``x`` gives a 1-d result)."""
    lay = _layout(m)
    t_tick = 1.0 / m.rate_hz
    g = m.g_m_s2
    ad = np.asarray(m.acc_ned_m_s2, float)
    jt = np.asarray(m.j_kg_m2, float)
    jap = np.asarray(m.j_ap_kg_m2 or m.j_kg_m2, float)
    rate_out = p.output == "rate"
    tau_a = m.actuator_tau_s
    kp, ki, kd = m.rate_kp, m.rate_ki, m.rate_kd
    i_act = 18
    i_int = 18 + lay.n_act
    mass = m.mass_kg
    ctrl = BacksteppingController(p)
    acc = tuple(float(a) for a in ad)
    h_pred = m.predictor_horizon_s
    i_est = 12 + lay.n_act + lay.n_int
    i_buf = i_est + 10

    def rhs(s: np.ndarray, u: np.ndarray) -> np.ndarray:
        # rows: p(3) v(3) R(9) w(3) act(4 or 0) integ(3 or 0); u: thrust + 3 per row
        r = s[:, 6:15]
        w = s[:, 15:18]
        gyro = np.cross(w, jt * w)
        integ = s[:, i_int:i_int + 3] if lay.n_int else 0.0
        out = np.empty_like(s)
        if lay.n_int and not rate_out:  # no rate loop in torque output: integrators idle
            out[:, i_int:i_int + 3] = 0.0
        if lay.n_act:
            act = s[:, i_act:i_act + 4]
            thrust, tau = act[:, 0], act[:, 1:4]
            w_dot = (tau - gyro) / jt
            if rate_out:
                e = u[:, 1:4] - w
                tau_cmd = jap * (kp * e + integ - kd * w_dot)
                if lay.n_int:
                    out[:, i_int:i_int + 3] = ki * e
            else:
                tau_cmd = u[:, 1:4]
            out[:, i_act] = (u[:, 0] - act[:, 0]) / tau_a
            out[:, i_act + 1:i_act + 4] = (tau_cmd - tau) / tau_a
        else:
            thrust = u[:, 0]
            if rate_out:
                e = u[:, 1:4] - w
                # tau = J_ap (kp e + i - kd w'), w' = (tau - gyro) / J: solved for tau
                a = jap / jt
                tau = (jap * (kp * e + integ) + a * kd * gyro) / (1.0 + a * kd)
                if lay.n_int:
                    out[:, i_int:i_int + 3] = ki * e
            else:
                tau = u[:, 1:4]
            w_dot = (tau - gyro) / jt
        k = -(thrust / mass)
        out[:, 0:3] = s[:, 3:6]
        out[:, 3] = k * r[:, 2]
        out[:, 4] = k * r[:, 5]
        out[:, 5] = k * r[:, 8] + g
        w1, w2, w3 = w[:, 0], w[:, 1], w[:, 2]
        for row in (0, 3, 6):  # R S(w), row by row
            a0, a1, a2 = r[:, row], r[:, row + 1], r[:, row + 2]
            out[:, 6 + row] = a1 * w3 - a2 * w2
            out[:, 7 + row] = a2 * w1 - a0 * w3
            out[:, 8 + row] = a0 * w2 - a1 * w1
        out[:, 15:18] = w_dot
        return out

    def integrate(s: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        if dt <= 0.0:
            return s
        n = max(1, int(math.ceil(m.substeps * dt / t_tick)))
        h = dt / n
        for _ in range(n):
            k1 = rhs(s, u)
            k2 = rhs(s + 0.5 * h * k1, u)
            k3 = rhs(s + 0.5 * h * k2, u)
            k4 = rhs(s + h * k3, u)
            s = s + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return s

    def control(x: np.ndarray, rr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One row: the command of this tick and the next estimates."""
        est = tuple(float(e) for e in x[i_est:i_est + 10])
        rt = tuple(float(v) for v in rr.ravel())
        st = VehicleState(0.0, tuple(x[0:3]), tuple(x[3:6]), rt, tuple(x[9:12]))  # type: ignore[arg-type]
        ref_t = 0.0
        if h_pred > 0.0 and rate_out:
            pred = LatencyPredictor(g, rate_tau_s=p.tau_ff_s, max_horizon_s=max(0.25, h_pred))
            for k in reversed(range(lay.n_buf)):  # oldest first
                b = x[i_buf + 4 * k:i_buf + 4 * k + 4]
                pred.record(-(k + 1) * t_tick, float(b[0]), (float(b[1]), float(b[2]),
                                                              float(b[3])))
            b1 = np.array(est[1:4]) + (p.delta / p.zeta) * rr[:, 2]  # the true-disturbance part
            st = pred.predict(st, h_pred, 1.0 / est[0], tuple(float(v) for v in b1))  # type: ignore[arg-type]
            ref_t = st.t_s
        ref = Reference(ref_t, tuple(0.5 * a * ref_t * ref_t for a in acc),  # type: ignore[arg-type]
                        tuple(a * ref_t for a in acc), acc)  # type: ignore[arg-type]
        ctrl.yaw_hold_rad = 0.0
        cmd, est_dot, _ = ctrl.evaluate(st, ref, est)  # type: ignore[arg-type]
        if isinstance(cmd, RateCommand):
            u_now = np.array([cmd.thrust_n, *cmd.omega_frd_rad_s])
        else:
            u_now = np.array([cmd.thrust_n, *cmd.torque_frd_nm])
        if p.adaptive:
            return u_now, np.array(est) + t_tick * np.array(est_dot)
        return u_now, np.array(est)

    def f(x_in: np.ndarray) -> np.ndarray:
        xs = np.atleast_2d(x_in)
        nb = xs.shape[0]
        rots = np.array([r0 @ _exp(x[6:9]) for x in xs])
        u_now = np.empty((nb, 4))
        new_est = np.empty((nb, 10))
        for b in range(nb):
            u_now[b], new_est[b] = control(xs[b], rots[b])

        def buf(k: int) -> np.ndarray:
            return xs[:, i_buf + 4 * k:i_buf + 4 * k + 4]

        # commands acting over this tick: u[k-N-1] for r, u[k-N] for the rest
        newer = u_now if lay.delay_ticks == 0 else buf(lay.delay_ticks - 1)
        older = buf(lay.n_buf - 1) if lay.n_buf else u_now
        s = np.concatenate([xs[:, 0:6], rots.reshape(nb, 9), xs[:, 9:12],
                            xs[:, 12:12 + lay.n_act + lay.n_int]], axis=1)
        s = integrate(s, older, lay.delay_frac_s)
        s = integrate(s, newer, t_tick - lay.delay_frac_s)
        # back to error coordinates about the reference's motion over the tick
        out = np.empty_like(xs)
        out[:, 0:3] = s[:, 0:3] - 0.5 * ad * t_tick * t_tick
        out[:, 3:6] = s[:, 3:6] - ad * t_tick
        for b in range(nb):
            u_, _, vt = np.linalg.svd(s[b, 6:15].reshape(3, 3))
            out[b, 6:9] = _log(r0.T @ (u_ @ vt))
        out[:, 9:12] = s[:, 15:18]
        out[:, 12:i_est] = s[:, 18:18 + lay.n_act + lay.n_int]
        out[:, i_est:i_buf] = new_est
        if lay.n_buf:
            out[:, i_buf:i_buf + 4] = u_now
            out[:, i_buf + 4:] = xs[:, i_buf:i_buf + 4 * (lay.n_buf - 1)]
        return out[0] if np.ndim(x_in) == 1 else out

    return f


def _scales(p: ControllerParams, m: LoopModel, x0: np.ndarray) -> np.ndarray:
    lay = _layout(m)
    jmean = float(np.mean(m.j_kg_m2))
    tq = jmean * 10.0
    th = max(abs(float(x0[12])) if lay.n_act else m.mass_kg * m.g_m_s2, 1e-6)
    h = np.empty(lay.n)
    h[0:6] = 1e-5
    h[6:9] = 1e-6
    h[9:12] = 1e-5
    i = 12
    if lay.n_act:
        h[i:i + 4] = [1e-6 * th, 1e-6 * tq, 1e-6 * tq, 1e-6 * tq]
        i += 4
    h[i:i + lay.n_int] = 1e-4
    i += lay.n_int
    d = 1.0 / m.mass_kg
    j1, j2, _ = p.j_nominal_kg_m2
    h[i:i + 10] = [1e-6 * d, 1e-6, 1e-6, 1e-6, 1e-6 * d, 1e-6, 1e-6, 1e-6,
                   1e-6 / j2, 1e-6 / j1]
    i += 10
    cmd_s = [1e-6 * th] + ([1e-5] * 3 if p.output == "rate" else [1e-6 * tq] * 3)
    for _ in range(lay.n_buf):
        h[i:i + 4] = cmd_s
        i += 4
    return h


def _jac(f: Any, x0: np.ndarray, h: np.ndarray) -> np.ndarray:
    n = x0.size
    d = np.diag(h)
    out = f(np.vstack([x0 + d, x0 - d]))
    return ((out[:n] - out[n:]) / (2.0 * h)[:, None]).T


def linearize(p: ControllerParams, m: LoopModel) -> Linearization:
    """The one-tick Jacobian at the equilibrium, its eigenvalues and spectral radius."""
    x0, r0 = equilibrium(p, m)
    f = tick_map(p, m, r0)
    resid = float(np.max(np.abs(f(x0) - x0)))
    jac = _jac(f, x0, _scales(p, m, x0))
    eig = np.linalg.eigvals(jac)
    neutral = np.abs(eig - 1.0) < NEUTRAL_TOL
    others = np.abs(eig[~neutral])
    rho = float(others.max()) if others.size else 0.0
    return Linearization(eig, int(neutral.sum()), rho, x0.size, resid, m.rate_hz)


def jacobian(p: ControllerParams, m: LoopModel) -> tuple[np.ndarray, np.ndarray]:
    """``(x*, dF/dx at x*)`` (for tests against finite differences of the simulator)."""
    x0, r0 = equilibrium(p, m)
    return x0, _jac(tick_map(p, m, r0), x0, _scales(p, m, x0))


def delay_margin_s(p: ControllerParams, m: LoopModel, *, max_extra_s: float = 0.3,
                   tol_s: float | None = None) -> float:
    """The extra transport delay the loop takes before it goes unstable (0: unstable
    already; ``max_extra_s``: at least that). Bisection on the linearised loop."""
    t = 1.0 / m.rate_hz
    tol = tol_s or max(0.25 * t, 0.001)
    if not linearize(p, m).stable:
        return 0.0
    lo, hi = 0.0, None
    step = max(2.0 * t, 0.01)
    x = step
    while x <= max_extra_s:
        if not linearize(p, replace(m, latency_s=m.latency_s + x)).stable:
            hi = x
            break
        lo = x
        x *= 2.0
    if hi is None:
        if linearize(p, replace(m, latency_s=m.latency_s + max_extra_s)).stable:
            return max_extra_s
        hi = max_extra_s
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if linearize(p, replace(m, latency_s=m.latency_s + mid)).stable:
            lo = mid
        else:
            hi = mid
    return lo
