"""The adaptive saturated backstepping controller of Sec. IV-B, corrected.

Implements eqs. (9)-(22) with the corrections derived in ``docs/controller.md``
(section "Section IV-B: the quadrotor", corrections 1-9; ``note N`` below means
correction N there):

* (12) keeps the term ``R S(delta) w``; (13) is ``T = n3 / hbar(Delta1_hat)``.
* ``n' `` uses ``d/dt hbar(b1_hat) = hbar'(b1_hat) * Lambda1 z20`` from law (15).
* ``zhat2``, ``zhat0`` use the projected estimates and the measured ``z1'``.
* ``B = alpha1 + k1 zeta alpha2 = R^T diag(c)``.
* (19) is elementwise; (21) has its sign flipped: ``b2_hat' = +Lambda2 B^T Omega^T z3``.
* Torque mapping (18): ``tau = [tau_d2, tau_d1, tau_yaw]`` with ``beta = [-1/J2, 1/J1]``.

With these, ``V' = (23)`` exactly along the continuous-time closed loop when
``J1 = J2`` and ``w3 = 0`` (the gyroscopic term of note 4 is otherwise the
only residual; the plant keeps it).

Estimator integration: the estimates are states of the controller, integrated
at the controller's rate by forward Euler, ``x[k+1] = x[k] + dt f(x[k], ...)``,
after the command of tick k has been computed from ``x[k]``. Projection acts on
the value used (``hbar(x)``), never on the raw state (Remark 1).

Rate output: body rates from the condition ``z3 = 0`` (eq. 16):
``w_cmd = [-n2/delta, n1/delta, w_yaw] + tau_ff [-Phi2, Phi1, 0] / delta``, with
``Phi`` the torque law's own estimate of ``n'`` and an optional per-axis clip.

Every tick runs on plain floats; no numpy on the hot path.

One cohesive file (about 530 lines): the parameters, the torque law, the rate law and
the five estimators share every intermediate of one tick (eqs. (9)-(22) written out
once, for speed), so they stay together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from offboard.control.saturation import Projection
from offboard.types import RateCommand, Reference, TorqueCommand, Vec3, VehicleState

# Estimator state layout: (Delta1, b1x, b1y, b1z, Delta2, b2x, b2y, b2z, beta1, beta2)
Estimates = tuple[float, float, float, float, float, float, float, float, float, float]
N_EST = 10


@dataclass(frozen=True, slots=True)
class ControllerParams:
    """Gains and bounds of Sec. IV-B. Units: SI; accelerations in m/s^2."""

    k1: float = 5.0
    k2: float = 3.0
    k3: float = 4.0
    zeta: float = 0.5
    gamma1: float = 0.8
    gamma2: float = 0.01
    lambda1: Vec3 = (0.01, 0.01, 0.01)
    lambda2: Vec3 = (0.01, 0.01, 0.01)
    gamma_beta: tuple[float, float] = (0.01, 0.01)
    sigma_max: float = 1.5
    delta: float = 0.05
    g_m_s2: float = 9.8
    m_min_kg: float = 0.1
    m_max_kg: float = 0.3
    m_hat0_kg: float = 0.15
    bbar_m_s2: float = 1.0
    b_hat0_m_s2: Vec3 = (0.0, 0.0, 0.0)
    eps_delta: float = 0.1
    eps_b: float = 0.05
    j_nominal_kg_m2: Vec3 = (6.5e-4, 6.5e-4, 1.3e-3)
    j_hat0_kg_m2: Vec3 = (6.5e-4, 6.5e-4, 1.3e-3)
    j_ratio_min: float = 0.3
    j_ratio_max: float = 3.0
    eps_beta_frac: float = 0.05
    output: str = "torque"  # "torque" | "rate"
    rate_clip_rad_s: float | None = None
    tau_ff_s: float = 0.0
    bias_compensation: bool = False
    bias_axis: str = "down"  # "down": shift the reference along NED z; "thrust": along b3_d
    # feed the law's pseudo-disturbance -(delta / zeta) b3_d forward into b1 (b3_d the
    # reference's thrust axis): b1_hat then carries only the true disturbance
    pseudo_ff: bool = False
    drag_max_1_s: float = 0.0  # linear-drag estimate bound (per mass, 1/s); 0: no estimate
    lambda_drag: Vec3 = (0.0, 0.0, 0.0)  # its adaptation rate per NED axis
    yaw_mode: str = "none"  # "none" | "hold" | "track"
    yaw_kp: float = 2.0
    yaw_kd: float = 3.0
    adaptive: bool = True

    def __post_init__(self) -> None:
        if self.output not in ("torque", "rate"):
            raise ValueError(f"output must be 'torque' or 'rate', got {self.output!r}")
        if self.bias_axis not in ("down", "thrust"):
            raise ValueError(f"bias_axis must be down|thrust, got {self.bias_axis!r}")
        if self.yaw_mode not in ("none", "hold", "track"):
            raise ValueError(f"yaw_mode must be none|hold|track, got {self.yaw_mode!r}")
        if not 0.0 < self.delta < self.zeta * self.sigma_max:
            raise ValueError(
                f"delta must be in (0, zeta*sigma_max = {self.zeta * self.sigma_max}); "
                f"got {self.delta}: no hover equilibrium exists otherwise"
            )
        if not 0.0 < self.m_min_kg < self.m_max_kg:
            raise ValueError("need 0 < m_min < m_max")
        if not self.m_min_kg <= self.m_hat0_kg <= self.m_max_kg:
            raise ValueError("m_hat0 must lie in [m_min, m_max]")

    # ---- derived quantities -------------------------------------------------
    def steady_offset_m(self) -> float:
        """Hover offset ``atanh(delta / (zeta sigma_max)) / k1 + zeta delta``
        (``docs/controller.md``, "Hover offset and bias compensation")."""
        return math.atanh(self.delta / (self.zeta * self.sigma_max)) / self.k1 + (
            self.zeta * self.delta
        )

    def offset_ned_m(self, acc_ned_m_s2: Vec3) -> Vec3:
        """The equilibrium position error while the reference accelerates at ``a_d``:
        ``z1 = atanh(delta b3 / (zeta sigma_max)) / k1 + zeta delta b3`` per component,
        ``b3 = (g u3 - a_d) / |g u3 - a_d|`` (``docs/design.md``, "The law's equilibrium")."""
        fx, fy, fz = -acc_ned_m_s2[0], -acc_ned_m_s2[1], self.g_m_s2 - acc_ned_m_s2[2]
        nrm = math.sqrt(fx * fx + fy * fy + fz * fz) or 1.0
        c = self.delta / (self.zeta * self.sigma_max)
        zd = self.zeta * self.delta
        return tuple(math.atanh(c * b) / self.k1 + zd * b  # type: ignore[return-value]
                     for b in (fx / nrm, fy / nrm, fz / nrm))

    def proj_delta(self) -> Projection:
        """Projection for ``Delta = 1/m`` on ``[1/m_max, 1/m_min]``."""
        return Projection(1.0 / self.m_max_kg, 1.0 / self.m_min_kg, self.eps_delta)

    def proj_b(self) -> Projection:
        """Projection for each disturbance component on ``[-bbar, bbar]``."""
        return Projection(-self.bbar_m_s2, self.bbar_m_s2, self.eps_b)

    def proj_beta(self) -> tuple[Projection, Projection]:
        """Projections for ``beta = [-1/J2, 1/J1]``; never cross zero (Remark 4)."""
        j1, j2, _ = self.j_nominal_kg_m2
        lo1, hi1 = -1.0 / (self.j_ratio_min * j2), -1.0 / (self.j_ratio_max * j2)
        lo2, hi2 = 1.0 / (self.j_ratio_max * j1), 1.0 / (self.j_ratio_min * j1)
        return (
            Projection(lo1, hi1, self.eps_beta_frac * abs(hi1)),
            Projection(lo2, hi2, self.eps_beta_frac * lo2),
        )

    def initial_estimates(self) -> Estimates:
        """``(Delta1, b1, Delta2, b2, beta)`` at t = 0."""
        d0 = 1.0 / self.m_hat0_kg
        bx, by, bz = self.b_hat0_m_s2
        j1, j2, _ = self.j_hat0_kg_m2
        return (d0, bx, by, bz, d0, bx, by, bz, -1.0 / j2, 1.0 / j1)

    def thrust_bound_paper_n(self, gu3_minus_acc_inf: float) -> float:
        """Eq. (28): ``m_max (||g u3 - pd''||_inf + bbar + k2 sigma_max + sigma_max)``."""
        s = self.sigma_max
        return self.m_max_kg * (gu3_minus_acc_inf + self.bbar_m_s2 + self.k2 * s + s)

    def thrust_bound_rigorous_n(self, gu3_minus_acc_2: float) -> float:
        """A bound that holds: ``(||g u3 - pd''|| + sqrt3 (bbar + eps_b + (k2+1) sigma_max))
        / (1/m_max - eps_Delta)``; see ``docs/controller.md``, "Thrust bounds"."""
        s3 = math.sqrt(3.0)
        smax = self.sigma_max
        num = gu3_minus_acc_2 + s3 * (self.bbar_m_s2 + self.eps_b + (self.k2 + 1.0) * smax)
        return num / (1.0 / self.m_max_kg - self.eps_delta)

    def sampling_delta_min(self, rate_hz: float) -> float:
        """Measured stability limit of a sampled loop: ``delta > 0.69 g / f_c``
        (``docs/controller.md``, "Sampled controller, actuators and the rate output")."""
        return 0.69 * self.g_m_s2 / rate_hz


@dataclass(frozen=True, slots=True)
class PlantTruth:
    """True parameters, known only to simulations; used to evaluate ``V``."""

    mass_kg: float
    j_kg_m2: Vec3
    b_v_m_s2: Vec3


class ControllerStatus(NamedTuple):
    """What one tick exposes: errors, estimates, bounds and Lyapunov terms.

    ``vdot_rhs`` is the right-hand side of (23) at this instant; ``V`` is set
    only when the controller was given the plant's truth (simulation).
    """

    z1: Vec3
    z2: Vec3
    z0: Vec3
    z3: tuple[float, float]
    z20: Vec3
    m_hat_kg: float
    m_hat2_kg: float
    b1_hat_m_s2: Vec3
    b2_hat_m_s2: Vec3
    j_hat_kg_m2: tuple[float, float]
    thrust_n: float
    thrust_bound_paper_n: float
    thrust_bound_rigorous_n: float
    vdot_rhs: float
    V: float | None = None


_Consts = tuple[
    float, float, float, float, float, float, float,  # k1 k2 k3 zeta smax delta g
    float, float, float, float, float, float,  # lambda1, lambda2
    float, float, float, float,  # gamma1 gamma2 gamma_beta
    bool, float, float | None, str,  # torque output, tau_ff, rate clip, yaw mode
    float, float, float, float, float, float, float, float,  # projection bounds
    float, float, float, float,  # m_max and the thrust-bound constants
]
"""The parameters one tick reads, unpacked at once (``BacksteppingController._c``)."""


@dataclass(slots=True)
class BacksteppingController:
    """Pure stateful wrapper: ``step(state, ref, dt) -> (command, status)``.

    The estimates are the only state (plus the held heading for ``yaw_mode:
    hold``). ``evaluate`` is the stateless law; ``step`` integrates the
    estimates by forward Euler after evaluating.
    """

    params: ControllerParams
    truth: PlantTruth | None = None
    est: Estimates = field(init=False)
    yaw_hold_rad: float | None = field(init=False, default=None)
    drag_hat: Vec3 = field(init=False, default=(0.0, 0.0, 0.0))  # raw drag estimate, 1/s
    _pd: Projection = field(init=False, repr=False)
    _pb: Projection = field(init=False, repr=False)
    _pbeta: tuple[Projection, Projection] = field(init=False, repr=False)
    _bias_m: float = field(init=False, repr=False)
    _bias_thrust: bool = field(init=False, repr=False)
    _drag_on: bool = field(init=False, repr=False)
    _pseudo_ff: bool = field(init=False, repr=False)
    _c: _Consts = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.est = self.params.initial_estimates()
        self._pd = self.params.proj_delta()
        self._pb = self.params.proj_b()
        self._pbeta = self.params.proj_beta()
        self._bias_m = self.params.steady_offset_m() if self.params.bias_compensation else 0.0
        self._bias_thrust = self.params.bias_compensation and self.params.bias_axis == "thrust"
        self._drag_on = self.params.drag_max_1_s > 0.0
        self._pseudo_ff = self.params.pseudo_ff
        if self._bias_thrust:
            self._bias_m = 0.0
        p = self.params
        smax = p.sigma_max
        s3 = math.sqrt(3.0)
        self._c = (
            p.k1, p.k2, p.k3, p.zeta, smax, p.delta, p.g_m_s2, *p.lambda1, *p.lambda2,
            p.gamma1, p.gamma2, *p.gamma_beta, p.output == "torque", p.tau_ff_s,
            p.rate_clip_rad_s, p.yaw_mode,
            self._pb.lower, self._pb.upper, self._pd.lower, self._pd.upper,
            self._pbeta[0].lower, self._pbeta[0].upper, self._pbeta[1].lower,
            self._pbeta[1].upper,
            p.m_max_kg, p.bbar_m_s2 + p.k2 * smax + smax,
            s3 * (p.bbar_m_s2 + p.eps_b + (p.k2 + 1.0) * smax),
            1.0 / (1.0 / p.m_max_kg - p.eps_delta),
        )

    def reset(self) -> None:
        """Back to the initial estimates."""
        self.est = self.params.initial_estimates()
        self.yaw_hold_rad = None
        self.drag_hat = (0.0, 0.0, 0.0)

    def raise_mass(self, m_kg: float) -> None:
        """``m_hat`` (both ``Delta`` estimates) raised to ``m_kg``, inside ``[m_min, m_max]``;
        never lowered. The take-off's thrust ramp (``docs/takeoff.md``); the law's
        adaptation (16) takes over from there. A non-adaptive law keeps its estimate."""
        p = self.params
        if not p.adaptive or not math.isfinite(m_kg):
            return
        d = 1.0 / min(max(m_kg, p.m_min_kg), p.m_max_kg)
        e = list(self.est)
        e[0], e[4] = min(e[0], d), min(e[4], d)
        self.est = tuple(e)  # type: ignore[assignment]

    def drag_value(self) -> Vec3:
        """The drag estimate in use: the raw one clipped to ``[0, drag_max_1_s]``."""
        hi = self.params.drag_max_1_s
        return tuple(min(max(d, 0.0), hi) for d in self.drag_hat)  # type: ignore[return-value]

    def drag_rate(self, state: VehicleState, z20: Vec3) -> Vec3:
        """``D_hat' = -Lambda_D z20 (.) v``: the law (15) for ``b = -D v``, the velocity its
        regressor (``docs/design.md``, "Rotor drag")."""
        lx, ly, lz = self.params.lambda_drag
        vx, vy, vz = state.vel_ned_m_s
        return (-lx * z20[0] * vx, -ly * z20[1] * vy, -lz * z20[2] * vz)

    def step(
        self, state: VehicleState, ref: Reference, dt_s: float, adapt: bool = True
    ) -> tuple[TorqueCommand | RateCommand, ControllerStatus]:
        """One controller tick: command from the current estimates, then Euler update
        (skipped with ``adapt`` False: the estimates frozen, e.g. on the ground)."""
        cmd, est_dot, status = self.evaluate(state, ref, self.est)
        if adapt and self.params.adaptive and self._drag_on:
            hi = self.params.drag_max_1_s
            eps = 0.05 * hi  # the raw state stays near its bounds (no wind-up)
            self.drag_hat = tuple(  # type: ignore[assignment]
                min(max(d + dt_s * r, -eps), hi + eps)
                for d, r in zip(self.drag_hat, self.drag_rate(state, status.z20)))
        if adapt and self.params.adaptive:
            e0, e1, e2, e3, e4, e5, e6, e7, e8, e9 = self.est
            f0, f1, f2, f3, f4, f5, f6, f7, f8, f9 = est_dot
            self.est = (e0 + dt_s * f0, e1 + dt_s * f1, e2 + dt_s * f2, e3 + dt_s * f3,
                        e4 + dt_s * f4, e5 + dt_s * f5, e6 + dt_s * f6, e7 + dt_s * f7,
                        e8 + dt_s * f8, e9 + dt_s * f9)
        return cmd, status

    def evaluate(
        self, state: VehicleState, ref: Reference, est: Estimates
    ) -> tuple[TorqueCommand | RateCommand, Estimates, ControllerStatus]:
        """The control law and the estimator derivatives at one instant (no mutation)."""
        (k1, k2, k3, zeta, smax, dl, g, l1x, l1y, l1z, l2x, l2y, l2z, gam1, gam2, gb1, gb2,
         torque_out, ff, clip, yaw_mode, blo, bhi, dlo, dhi, e1lo, e1hi, e2lo, e2hi,
         m_max, paper_c, rig_c, rig_k) = self._c
        tanh = math.tanh

        px, py, pz = state.pos_ned_m
        vx, vy, vz = state.vel_ned_m_s
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = state.rot_body_to_ned
        w1, w2, w3 = state.omega_frd_rad_s
        pdx, pdy, pdz = ref.pos_ned_m
        pdz -= self._bias_m  # bias compensation shifts the reference up (NED)
        vdx, vdy, vdz = ref.vel_ned_m_s
        adx, ady, adz = ref.acc_ned_m_s2
        jdx, jdy, jdz = ref.jerk_ned_m_s3
        d1, b1x, b1y, b1z, d2, b2x, b2y, b2z, be1, be2 = est
        drag = self._drag_on
        if drag:  # the drag estimate, a disturbance linear in the velocity
            cx_, cy_, cz_ = self.drag_value()
            fx_, fy_, fz_ = -cx_ * vx, -cy_ * vy, -cz_ * vz
        else:
            fx_ = fy_ = fz_ = 0.0
        if self._bias_thrust or self._pseudo_ff:
            # the acceleration the thrust axis must hold: a_d less the disturbances
            bb = self._pb
            aex, aey, aez = (adx - bb.value(b2x) - fx_, ady - bb.value(b2y) - fy_,
                             adz - bb.value(b2z) - fz_)
        if self._bias_thrust:  # ... or along the equilibrium thrust axis
            ox, oy, oz = self.params.offset_ned_m((aex, aey, aez))
            pdx -= ox
            pdy -= oy
            pdz -= oz

        ffx = ffy = ffz = 0.0  # the pseudo-disturbance feed-forward and its rate
        dfx = dfy = dfz = 0.0
        if self._pseudo_ff:
            qx, qy, qz = -aex, -aey, g - aez  # g u3 - (a_d - b2_hat - drag)
            qn = math.sqrt(qx * qx + qy * qy + qz * qz) or 1.0
            qx, qy, qz = qx / qn, qy / qn, qz / qn
            kf = -dl / zeta
            ffx, ffy, ffz = kf * qx, kf * qy, kf * qz
            # d/dt of q/|q| with q' = -j_d: (I - q q^T) q' / |q|
            qj = -(qx * jdx + qy * jdy + qz * jdz)
            dfx = kf * (-jdx - qj * qx) / qn
            dfy = kf * (-jdy - qj * qy) / qn
            dfz = kf * (-jdz - qj * qz) / qn

        # (9)-(11): z1, z1' ; (10): z2 = z1' - R delta
        z1x = px - pdx
        z1y = py - pdy
        z1z = pz - pdz
        e1x = vx - vdx
        e1y = vy - vdy
        e1z = vz - vdz
        z2x = e1x - dl * r02
        z2y = e1y - dl * r12
        z2z = e1z - dl * r22
        z0x = k1 * (z1x + zeta * z2x)
        z0y = k1 * (z1y + zeta * z2y)
        z0z = k1 * (z1z + zeta * z2z)
        t0x = tanh(z0x)
        t0y = tanh(z0y)
        t0z = tanh(z0z)
        s0x = smax * t0x
        s0y = smax * t0y
        s0z = smax * t0z
        q0x = smax * (1.0 - t0x * t0x)  # sigma'(z0)
        q0y = smax * (1.0 - t0y * t0y)
        q0z = smax * (1.0 - t0z * t0z)
        z20x = z2x + zeta * s0x
        z20y = z2y + zeta * s0y
        z20z = z2z + zeta * s0z
        t2x = tanh(z20x)
        t2y = tanh(z20y)
        t2z = tanh(z20z)
        s2x = smax * t2x
        s2y = smax * t2y
        s2z = smax * t2z
        q2x = smax * (1.0 - t2x * t2x)  # sigma'(z20)
        q2y = smax * (1.0 - t2y * t2y)
        q2z = smax * (1.0 - t2z * t2z)

        # projections: identity inside the bounds (fast path), hbar outside
        pb = self._pb
        h1x = b1x if blo <= b1x <= bhi else pb.value(b1x)
        h1y = b1y if blo <= b1y <= bhi else pb.value(b1y)
        h1z = b1z if blo <= b1z <= bhi else pb.value(b1z)
        if drag:
            h1x += fx_
            h1y += fy_
            h1z += fz_
        h1x += ffx
        h1y += ffy
        h1z += ffz

        # a and n = R^T a (note 2)
        ax = h1x - adx + k2 * s2x + s0x
        ay = h1y - ady + k2 * s2y + s0y
        az = h1z - adz + k2 * s2z + g + s0z
        n1 = r00 * ax + r10 * ay + r20 * az
        n2 = r01 * ax + r11 * ay + r21 * az
        n3 = r02 * ax + r12 * ay + r22 * az

        pd = self._pd
        hd1 = d1 if dlo <= d1 <= dhi else pd.value(d1)
        thrust = n3 / hd1  # (13)

        # (14), (15)
        d1_dot = -gam1 * thrust * (z20x * r02 + z20y * r12 + z20z * r22)
        b1x_dot = l1x * z20x
        b1y_dot = l1y * z20y
        b1z_dot = l1z * z20z

        # (16): z3 = Omega (S(delta) w + n), S(delta) w = delta [-w2, w1, 0]
        z3a = n1 - dl * w2
        z3b = n2 + dl * w1

        # note 6: estimated z2', z0'
        hd2 = d2 if dlo <= d2 <= dhi else pd.value(d2)
        h2x = b2x if blo <= b2x <= bhi else pb.value(b2x)
        h2y = b2y if blo <= b2y <= bhi else pb.value(b2y)
        h2z = b2z if blo <= b2z <= bhi else pb.value(b2z)
        if drag:
            h2x += fx_
            h2y += fy_
            h2z += fz_
        tr2 = hd2 * thrust
        # R S(delta) w = delta (-w2 col1 + w1 col2)
        rsx = dl * (-w2 * r00 + w1 * r01)
        rsy = dl * (-w2 * r10 + w1 * r11)
        rsz = dl * (-w2 * r20 + w1 * r21)
        zh2x = -tr2 * r02 + h2x - adx + rsx
        zh2y = -tr2 * r12 + h2y - ady + rsy
        zh2z = -tr2 * r22 + g + h2z - adz + rsz
        zh0x = k1 * (e1x + zeta * zh2x)
        zh0y = k1 * (e1y + zeta * zh2y)
        zh0z = k1 * (e1z + zeta * zh2z)

        # note 5/8: Phi = -w x n + R^T (dhbar(b1) - pd''' + k2 D20 zh2 + D0 (1 + zeta k2 D20) zh0),
        # and z20 folded in for the torque law: R^T (... + z20)
        ux = (b1x_dot if blo <= b1x <= bhi else pb.deriv(b1x) * b1x_dot) - jdx
        ux += k2 * q2x * zh2x + q0x * (1.0 + zeta * k2 * q2x) * zh0x
        uy = (b1y_dot if blo <= b1y <= bhi else pb.deriv(b1y) * b1y_dot) - jdy
        uy += k2 * q2y * zh2y + q0y * (1.0 + zeta * k2 * q2y) * zh0y
        uz = (b1z_dot if blo <= b1z <= bhi else pb.deriv(b1z) * b1z_dot) - jdz
        uz += k2 * q2z * zh2z + q0z * (1.0 + zeta * k2 * q2z) * zh0z
        if drag:  # d/dt (-D v) ~ -D a_d
            ux -= cx_ * adx
            uy -= cy_ * ady
            uz -= cz_ * adz
        ux += dfx
        uy += dfy
        uz += dfz
        phi1 = -(w2 * n3 - w3 * n2) + r00 * ux + r10 * uy + r20 * uz
        phi2 = -(w3 * n1 - w1 * n3) + r01 * ux + r11 * uy + r21 * uz
        rz1 = r00 * z20x + r10 * z20y + r20 * z20z  # (R^T z20)_1
        rz2 = r01 * z20x + r11 * z20y + r21 * z20z

        # (22)
        hbe1 = be1 if e1lo <= be1 <= e1hi else self._pbeta[0].value(be1)
        hbe2 = be2 if e2lo <= be2 <= e2hi else self._pbeta[1].value(be2)
        sz3a = smax * tanh(z3a)
        sz3b = smax * tanh(z3b)
        tau_d1 = -(phi1 + k3 * sz3a + rz1) / (dl * hbe1)
        tau_d2 = -(phi2 + k3 * sz3b + rz2) / (dl * hbe2)

        # note 7: B = R^T diag(c), c = k2 D20 + k1 zeta D0 (zeta k2 D20 + 1)
        kz = k1 * zeta
        cx = k2 * q2x + kz * q0x * (zeta * k2 * q2x + 1.0)
        cy = k2 * q2y + kz * q0y * (zeta * k2 * q2y + 1.0)
        cz = k2 * q2z + kz * q0z * (zeta * k2 * q2z + 1.0)
        # (20): Delta2' = -gamma2 z3^T Omega B T R u3
        cux = cx * r02
        cuy = cy * r12
        cuz = cz * r22
        ob1 = r00 * cux + r10 * cuy + r20 * cuz
        ob2 = r01 * cux + r11 * cuy + r21 * cuz
        d2_dot = -gam2 * thrust * (z3a * ob1 + z3b * ob2)
        # (21), corrected sign: b2' = +Lambda2 B^T Omega^T z3 = Lambda2 c (R [z3a, z3b, 0])
        b2x_dot = l2x * cx * (r00 * z3a + r01 * z3b)
        b2y_dot = l2y * cy * (r10 * z3a + r11 * z3b)
        b2z_dot = l2z * cz * (r20 * z3a + r21 * z3b)

        # yaw (the paper leaves tau3 = 0 and heading uncontrolled)
        yaw_cmd = 0.0
        if yaw_mode != "none":
            p = self.params
            yaw = math.atan2(r10, r00)
            if yaw_mode == "hold":
                if self.yaw_hold_rad is None:
                    self.yaw_hold_rad = yaw
                yaw_ref, yaw_rate_ref = self.yaw_hold_rad, 0.0
            else:
                yaw_ref, yaw_rate_ref = ref.yaw_rad, ref.yaw_rate_rad_s
            err = math.remainder(yaw - yaw_ref, 2.0 * math.pi)
            if not torque_out:
                yaw_cmd = yaw_rate_ref - p.yaw_kp * err
            else:
                yaw_cmd = p.j_nominal_kg_m2[2] * (
                    -p.yaw_kp * err - p.yaw_kd * (w3 - yaw_rate_ref)
                )

        cmd: TorqueCommand | RateCommand
        if torque_out:
            be1_dot = gb1 * dl * tau_d1 * z3a  # (19), elementwise
            be2_dot = gb2 * dl * tau_d2 * z3b
            cmd = TorqueCommand(thrust, (tau_d2, tau_d1, yaw_cmd))  # (18)
        else:
            be1_dot = 0.0  # no torque is applied: nothing to learn inertia from
            be2_dot = 0.0
            wx_cmd = (-n2 - ff * phi2) / dl
            wy_cmd = (n1 + ff * phi1) / dl
            if clip is not None:
                wx_cmd = clip if wx_cmd > clip else (-clip if wx_cmd < -clip else wx_cmd)
                wy_cmd = clip if wy_cmd > clip else (-clip if wy_cmd < -clip else wy_cmd)
            cmd = RateCommand(thrust, (wx_cmd, wy_cmd, yaw_cmd))

        est_dot = (d1_dot, b1x_dot, b1y_dot, b1z_dot, d2_dot, b2x_dot, b2y_dot, b2z_dot,
                   be1_dot, be2_dot)

        # bounds at the current reference acceleration
        gx, gy, gz = -adx, -ady, g - adz
        inf_n = max(abs(gx), abs(gy), abs(gz))
        two_n = math.sqrt(gx * gx + gy * gy + gz * gz)
        # (23) right-hand side
        vdot_rhs = (
            -k2 * (z20x * s2x + z20y * s2y + z20z * s2z)
            - zeta * (s0x * s0x + s0y * s0y + s0z * s0z)
            - k3 * (z3a * sz3a + z3b * sz3b)
            + dl * (s0x * r02 + s0y * r12 + s0z * r22)
        )
        status = ControllerStatus(
            z1=(z1x, z1y, z1z),
            z2=(z2x, z2y, z2z),
            z0=(z0x, z0y, z0z),
            z3=(z3a, z3b),
            z20=(z20x, z20y, z20z),
            m_hat_kg=1.0 / hd1,
            m_hat2_kg=1.0 / hd2,
            b1_hat_m_s2=(h1x, h1y, h1z),
            b2_hat_m_s2=(h2x, h2y, h2z),
            j_hat_kg_m2=(1.0 / hbe2, -1.0 / hbe1),
            thrust_n=thrust,
            thrust_bound_paper_n=m_max * (inf_n + paper_c),  # (28)
            thrust_bound_rigorous_n=(two_n + rig_c) * rig_k,
            vdot_rhs=vdot_rhs,
            V=None if self.truth is None else self.lyapunov(state, ref, est, self.truth),
        )
        return cmd, est_dot, status

    def lyapunov(
        self, state: VehicleState, ref: Reference, est: Estimates, truth: PlantTruth
    ) -> float:
        """``V`` of Theorem 2's proof; needs the true mass, inertia and disturbance."""
        v_state, v_est = self.lyapunov_parts(state, ref, est, truth)
        return v_state + v_est

    def lyapunov_parts(
        self, state: VehicleState, ref: Reference, est: Estimates, truth: PlantTruth
    ) -> tuple[float, float]:
        """``V`` split into its error part (z2, z0, z3) and its estimation-error part."""
        p = self.params
        px, py, pz = state.pos_ned_m
        vx, vy, vz = state.vel_ned_m_s
        r = state.rot_body_to_ned
        w1, w2, _ = state.omega_frd_rad_s
        pdx, pdy, pdz = ref.pos_ned_m
        pdz -= self._bias_m
        if self._bias_thrust:
            ox, oy, oz = p.offset_ned_m(ref.acc_ned_m_s2)
            pdx, pdy, pdz = pdx - ox, pdy - oy, pdz - oz
        vdx, vdy, vdz = ref.vel_ned_m_s
        dl = p.delta
        z2 = (vx - vdx - dl * r[2], vy - vdy - dl * r[5], vz - vdz - dl * r[8])
        z1 = (px - pdx, py - pdy, pz - pdz)
        z0 = [p.k1 * (z1[i] + p.zeta * z2[i]) for i in range(3)]
        n = self.evaluate_n(state, ref, est)
        z3a = n[0] - dl * w2
        z3b = n[1] + dl * w1
        v = 0.5 * (z2[0] ** 2 + z2[1] ** 2 + z2[2] ** 2)
        v += p.sigma_max * sum(_ln_cosh(z) for z in z0) / p.k1
        v += 0.5 * (z3a * z3a + z3b * z3b)
        if not p.adaptive:
            return v, 0.0
        delta_true = 1.0 / truth.mass_kg
        d1, b1x, b1y, b1z, d2, b2x, b2y, b2z, be1, be2 = est
        ve = self._pd.lyapunov_term(d1, delta_true) / p.gamma1
        ve += self._pd.lyapunov_term(d2, delta_true) / p.gamma2
        for bh, bt, lam in zip((b1x, b1y, b1z), truth.b_v_m_s2, p.lambda1):
            ve += self._pb.lyapunov_term(bh, bt) / lam
        for bh, bt, lam in zip((b2x, b2y, b2z), truth.b_v_m_s2, p.lambda2):
            ve += self._pb.lyapunov_term(bh, bt) / lam
        if p.output == "torque":
            j1, j2, _ = truth.j_kg_m2
            ve += self._pbeta[0].lyapunov_term(be1, -1.0 / j2) / p.gamma_beta[0]
            ve += self._pbeta[1].lyapunov_term(be2, 1.0 / j1) / p.gamma_beta[1]
        return v, ve

    def lyapunov_est_rate(self, est: Estimates, est_dot: Estimates, truth: PlantTruth) -> float:
        """d/dt of the estimation-error part of V: ``sum (hbar(x) - x_true) x' / gain``."""
        p = self.params
        if not p.adaptive:
            return 0.0
        dt_ = 1.0 / truth.mass_kg
        out = (self._pd.value(est[0]) - dt_) * est_dot[0] / p.gamma1
        out += (self._pd.value(est[4]) - dt_) * est_dot[4] / p.gamma2
        for i in range(3):
            bt = truth.b_v_m_s2[i]
            out += (self._pb.value(est[1 + i]) - bt) * est_dot[1 + i] / p.lambda1[i]
            out += (self._pb.value(est[5 + i]) - bt) * est_dot[5 + i] / p.lambda2[i]
        if p.output == "torque":
            j1, j2, _ = truth.j_kg_m2
            out += (self._pbeta[0].value(est[8]) + 1.0 / j2) * est_dot[8] / p.gamma_beta[0]
            out += (self._pbeta[1].value(est[9]) - 1.0 / j1) * est_dot[9] / p.gamma_beta[1]
        return out

    def evaluate_n(self, state: VehicleState, ref: Reference, est: Estimates) -> Vec3:
        """``n = R^T a`` (note 2), for diagnostics and the Lyapunov function."""
        p = self.params
        smax, k1, k2, zeta, dl = p.sigma_max, p.k1, p.k2, p.zeta, p.delta
        r = state.rot_body_to_ned
        pd = list(ref.pos_ned_m)
        pd[2] -= self._bias_m
        if self._bias_thrust:
            pd = [a - b for a, b in zip(pd, self.params.offset_ned_m(ref.acc_ned_m_s2))]
        a = []
        for i in range(3):
            z1 = state.pos_ned_m[i] - pd[i]
            z2 = state.vel_ned_m_s[i] - ref.vel_ned_m_s[i] - dl * r[3 * i + 2]
            s0 = smax * math.tanh(k1 * (z1 + zeta * z2))
            s2 = smax * math.tanh(z2 + zeta * s0)
            a.append(
                self._pb.value(est[1 + i]) - ref.acc_ned_m_s2[i] + k2 * s2 + s0
                + (p.g_m_s2 if i == 2 else 0.0)
            )
        return (
            r[0] * a[0] + r[3] * a[1] + r[6] * a[2],
            r[1] * a[0] + r[4] * a[1] + r[7] * a[2],
            r[2] * a[0] + r[5] * a[1] + r[8] * a[2],
        )


def _ln_cosh(x: float) -> float:
    ax = abs(x)
    return ax + math.log1p(math.exp(-2.0 * ax)) - math.log(2.0)
