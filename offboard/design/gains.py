"""``controller.gains: auto``: the gains of Sec. IV-B designed from what a companion knows.

The rule (``docs/design.md`` derives it):

1. **Attitude loop.** The law's attitude part drives the thrust axis towards the commanded
   acceleration with bandwidth ``w_att = |a| / delta ~ g / delta`` (rate output: ``z3 = 0``
   gives ``b3' = (a - (a.b3) b3) / delta``; torque output adds the ``z3`` loop, set to the
   same rate, ``k3 sigma_max = w_att``). It must sit well below what the inner chain
   passes: the autopilot's rate loop, the actuator lag, the link latency and the sample
   hold. ``delta`` is the smallest value on a geometric grid for which the loop linearised
   at hover and at the plan's most demanding point (:mod:`offboard.design.linear`) is
   stable at every mass corner (and inertia corner, torque output) with a delay margin of
   at least ``max(2 / f_c, 0.25 tau_in)``, ``tau_in`` the sum of the inner lags.
2. **Position loop.** With the attitude loop fast, the small-signal translational error
   obeys ``(1 + A tau) e'' + A e' + B e = 0`` with ``tau = delta / g``,
   ``A = k2 s + k1 zeta s (k2 s zeta + 1)``, ``B = k1 s (1 + k2 s zeta)`` and ``s =
   sigma_max``; ``k1, k2`` place both roots at ``w_pos = w_att / 5`` (critical damping),
   ``w_pos`` at most 3 rad/s (real roots need ``w_pos <= 2 / zeta``).
   ``zeta = 0.5`` (the paper's); where no ``delta`` passes with it, 1 and then 2 are
   tried: the law's pseudo-disturbance ``(delta / zeta) b3`` (rule 4) feeds the tilt back
   with a gain of about ``1 / zeta`` that no ``delta`` weakens, and it is what a slow
   inner loop's resonance cannot take (``docs/design.md``). ``sigma_max = max(1.5,
   delta / (0.4 zeta))`` keeps the hover point ``sigma(z0) = delta / zeta`` in the
   saturation's linear part.
3. **Adaptation in scale-free terms.** About hover the mass estimate converges with time
   constant ``tau_m = (1 + k2 zeta s) / (gamma1 g^2 zeta m^2)`` and the disturbance
   estimate with ``tau_b = (1 + k2 zeta s) / (zeta lambda1)``; gamma1 and lambda1 follow
   from ``adaptation.mass_tau_s`` (default ``max(1.5 s, 1 / w_pos)``) and
   ``adaptation.disturbance_tau_s`` (default ``max(60 s, 30 tau_m)``; horizontally the
   fastest of ``max(5 s, 3 tau_m)``, ``max(15 s, 10 tau_m)`` that keeps the margins,
   :func:`faster_horizontal_b`), so one template
   serves a 30 g and a 3 kg vehicle. gamma2 and lambda2 keep the paper's ratios; the
   inertia rates scale as ``1 / (delta J^2)`` from the paper's.
4. **The law's equilibrium.** At a fixed point ``z20 = 0`` needs ``sigma(z0) = (delta /
   zeta) b3``: a pseudo-disturbance ``b1`` must carry, and along a circle it turns with
   the thrust axis. The design feeds it forward (``pseudo_ff``: ``-(delta / zeta) b3_d``
   along the reference's thrust axis, its rate in ``Phi``), so ``b_hat`` starts at 0 and
   carries only the true disturbance; its projection bound stays widened by ``delta /
   zeta``, and the hover offset is compensated along the same axis. The check adds
   robustness corners: the actuator lag ``UNCERTAINTY`` times longer and the rate loop
   ``UNCERTAINTY`` times softer (:func:`loop_models`).
5. **Rate output.** ``tau_ff`` is the candidate (0, the rate loop's time constant, plus the
   actuator lag) with the largest delay margin; the clip is a guard at 0.6 x
   ``safety.max_rate_rad_s``, not a tuning element.

6. **Rotor drag.** A linear-drag estimate ``b = -D v`` (the law (15) with the velocity as
   regressor, ``D_hat' = -Lambda_D z20 v``, ``D_hat`` in ``[0, vehicle.drag_max_1_s]``,
   horizontal axes) converges in ``tau_m`` at the plan's speed: ``lambda_D = (1 + k2 zeta s)
   / (zeta tau_m v^2)``. Drag turns with the velocity, so the constant-``b`` estimate
   cannot follow it, and the soft position loop a large ``delta`` needs leaves it as error.

Pure: no clock, no I/O.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import Any

from offboard.control.backstepping import ControllerParams
from offboard.design.linear import LoopModel, delay_margin_s, linearize
from offboard.types import Vec3

__all__ = ["DELTA_PAPER", "J_PAPER", "Design", "InnerLoop", "design", "loop_models"]

J_PAPER = 6.5e-4
DELTA_PAPER = 0.05
ZETA = 0.5  # the paper's
ZETAS = (ZETA, 1.0, 2.0)  # tried in turn when no delta passes (rule 1)
SEPARATION = 5.0  # w_att / w_pos
W_POS_MAX = 3.0  # rad/s (the structure needs w_pos <= 2 / zeta for real roots)
DELTA_MAX = 6.0  # m/s: beyond it the design gives up
DELTA_STEP = 1.2
UNCERTAINTY = 1.2  # the stated actuator lag and rate-loop gain may be off by this factor


@dataclass(frozen=True)
class InnerLoop:
    """What the companion knows of everything between its command and the motion."""

    rate_hz: float
    actuator_tau_s: float
    rate_pid: tuple[float, float, float]  # kp 1/s, ki 1/s^2, kd (angular-acceleration units)
    latency_s: float = 0.0
    predictor_horizon_s: float = 0.0

    def tau_in_s(self, output: str) -> float:
        """The inner lags added up: actuator, rate loop (rate output), latency, one tick."""
        rl = 1.0 / self.rate_pid[0] if output == "rate" else 0.0
        return self.actuator_tau_s + rl + self.latency_s + 1.0 / self.rate_hz


@dataclass(frozen=True)
class Design:
    """The designed parameters and the numbers behind them."""

    params: ControllerParams | None  # None: no design passes (see ``why``)
    w_att_rad_s: float
    w_pos_rad_s: float
    tau_in_s: float
    delay_margin_s: float
    delay_margin_required_s: float
    mass_tau_s: float
    disturbance_tau_s: float
    tried: tuple[tuple[float, float], ...]  # (delta, 1 passed / 0 failed) per candidate
    why: str = ""

    def summary(self) -> dict[str, Any]:
        p = self.params
        out: dict[str, Any] = {
            "w_att_rad_s": self.w_att_rad_s, "w_pos_rad_s": self.w_pos_rad_s,
            "tau_in_s": self.tau_in_s, "delay_margin_s": self.delay_margin_s,
            "delay_margin_required_s": self.delay_margin_required_s,
            "mass_tau_s": self.mass_tau_s, "disturbance_tau_s": self.disturbance_tau_s,
            "why": self.why,
        }
        if p is not None:
            out.update(k1=p.k1, k2=p.k2, k3=p.k3, zeta=p.zeta, sigma_max=p.sigma_max,
                       delta=p.delta, gamma1=p.gamma1, gamma2=p.gamma2,
                       lambda1=list(p.lambda1), lambda2=list(p.lambda2),
                       gamma_beta=list(p.gamma_beta), tau_ff_s=p.tau_ff_s,
                       rate_clip_rad_s=p.rate_clip_rad_s, bbar_ctrl_m_s2=p.bbar_m_s2,
                       b_hat0_m_s2=list(p.b_hat0_m_s2))
        return out


def _position_gains(w_pos: float, tau: float, s: float, zeta: float) -> tuple[float, float]:
    """``(k1, k2)`` placing both roots of ``(1 + A tau) x^2 + A x + B`` at ``-w_pos``."""
    a = 2.0 * w_pos / (1.0 - 2.0 * w_pos * tau)
    b = w_pos * w_pos * (1.0 + a * tau)
    k2 = (a - zeta * b) / s
    k2 = max(k2, 0.3)
    k1 = b / (s * (1.0 + k2 * s * zeta))
    return k1, k2


def gains_for_delta(base: ControllerParams, delta: float, inner: InnerLoop, m_nom_kg: float,
                    bbar_m_s2: float, j_nom: Vec3, max_rate_rad_s: float,
                    mass_tau_s: float | None, disturbance_tau_s: float | None,
                    g: float, drag_max_1_s: float = 0.0, speed_m_s: float = 0.0,
                    zeta: float = ZETA
                    ) -> tuple[ControllerParams, float, float, float, float]:
    """The whole parameter set for one ``delta``: ``(params, w_att, w_pos, tau_m, tau_b)``."""
    w_att = g / delta
    w_pos = min(w_att / SEPARATION, W_POS_MAX, 2.0 / zeta)
    s = max(1.5, delta / (0.4 * zeta))
    k1, k2 = _position_gains(w_pos, delta / g, s, zeta)
    k3 = w_att / s
    tau_m = mass_tau_s if mass_tau_s is not None else max(1.5, 1.0 / w_pos)
    tau_b = disturbance_tau_s if disturbance_tau_s is not None else max(60.0, 30.0 * tau_m)
    c = 1.0 + k2 * zeta * s
    gamma1 = c / (tau_m * g * g * zeta * m_nom_kg * m_nom_kg)
    lam1 = c / (zeta * tau_b)
    gb = tuple(0.01 * DELTA_PAPER * J_PAPER**2 / (delta * j * j) for j in (j_nom[1], j_nom[0]))
    pseudo = delta / zeta
    # rule 6: the drag estimate converges in tau_m at the plan's speed (horizontal only: a
    # vertical one would trade against the mass estimate)
    lam_d = c / (zeta * tau_m * max(speed_m_s, 0.1) ** 2) if drag_max_1_s > 0.0 else 0.0
    p = replace(
        base, k1=k1, k2=k2, k3=k3, zeta=zeta, sigma_max=s, delta=delta,
        gamma1=gamma1, gamma2=gamma1 * 0.0125, lambda1=(lam1,) * 3, lambda2=(lam1,) * 3,
        gamma_beta=(gb[0], gb[1]), bbar_m_s2=bbar_m_s2 + pseudo,
        b_hat0_m_s2=(0.0, 0.0, 0.0), pseudo_ff=True, bias_compensation=True,
        bias_axis="thrust",
        rate_clip_rad_s=0.6 * max_rate_rad_s if base.output == "rate" else None,
        tau_ff_s=0.0, drag_max_1_s=drag_max_1_s, lambda_drag=(lam_d, lam_d, 0.0),
    )
    return p, w_att, w_pos, tau_m, tau_b


def loop_models(p: ControllerParams, inner: InnerLoop, m_range_kg: tuple[float, float],
                j_nom: Vec3, acc_peak_ned_m_s2: Vec3, g: float) -> list[LoopModel]:
    """The corners the check linearises: mass at both bounds, hover and the plan's peak
    acceleration; in torque output the true inertia at both ratio bounds too."""
    kp, ki, kd = inner.rate_pid if p.output == "rate" else (200.0, 0.0, 0.0)
    js: list[Vec3] = [j_nom]
    if p.output == "torque":
        lo, hi = p.j_ratio_min, p.j_ratio_max
        js = [(lo * j_nom[0], lo * j_nom[1], lo * j_nom[2]),
              (hi * j_nom[0], hi * j_nom[1], hi * j_nom[2])]
    accs: list[Vec3] = [(0.0, 0.0, 0.0)]
    if math.hypot(*acc_peak_ned_m_s2) > 1e-6:
        accs.append(acc_peak_ned_m_s2)
    out = []
    for m in m_range_kg:
        for j in js:
            for a in accs:
                out.append(LoopModel(
                    mass_kg=m, j_kg_m2=j, rate_hz=inner.rate_hz,
                    actuator_tau_s=inner.actuator_tau_s, rate_kp=kp, rate_ki=ki, rate_kd=kd,
                    latency_s=inner.latency_s, predictor_horizon_s=inner.predictor_horizon_s,
                    acc_ned_m_s2=a, g_m_s2=g))
    # robustness: the lags and the rate loop are known only roughly. A loop that is stable
    # only for the stated values can hide a nearly undamped inner-loop resonance (the 30 g
    # vehicle: 0.3 % damping at 51 rad/s, unstable with 25 % more motor lag, limit-cycling
    # in simulation); at hover and the heavy corner, the lag is UNCERTAINTY times longer
    # and the rate loop UNCERTAINTY times softer
    base_lm = out[-1] if len(accs) == 1 else out[-2]
    if inner.actuator_tau_s > 0.0:
        out.append(replace(base_lm, actuator_tau_s=UNCERTAINTY * inner.actuator_tau_s))
    if p.output == "rate":
        out.append(replace(base_lm, rate_kp=kp / UNCERTAINTY, rate_ki=ki / UNCERTAINTY,
                           rate_kd=kd / UNCERTAINTY))
    return out


def required_margin_s(inner: InnerLoop, output: str) -> float:
    """The delay margin a design must keep: two ticks, or a quarter of the inner lags."""
    return max(2.0 / inner.rate_hz, 0.25 * inner.tau_in_s(output))


def passes(p: ControllerParams, models: list[LoopModel], need_s: float) -> bool:
    """Every corner stable with 0, half and all of ``need_s`` added to its latency (delay
    can stabilise a lightly damped inner loop, so one point does not tell)."""
    return all(linearize(p, replace(lm, latency_s=lm.latency_s + x)).stable
               for x in (need_s, 0.5 * need_s, 0.0) for lm in models)


def worst_margin(p: ControllerParams, models: list[LoopModel], cap_s: float) -> float:
    """The smallest delay margin over the corners (0 when one is unstable), up to cap_s."""
    worst = cap_s
    for lm in models:
        worst = min(worst, delay_margin_s(p, lm, max_extra_s=cap_s))
        if worst <= 0.0:
            return 0.0
    return worst


def faster_horizontal_b(p: ControllerParams, models: list[LoopModel], need_s: float,
                        tau_m: float) -> ControllerParams:
    """Rule 3b: horizontally nothing competes with the mass estimate (it acts along the
    thrust), so the horizontal disturbance estimate may be much faster than the vertical
    one (an estimator's tilt bias, a wind, what the drag estimate misses): the fastest of
    ``max(5 s, 3 tau_m)``, ``max(15 s, 10 tau_m)`` that keeps the design's margins."""
    c = 1.0 + p.k2 * p.zeta * p.sigma_max
    for tau_bh in (max(5.0, 3.0 * tau_m), max(15.0, 10.0 * tau_m)):
        lam = c / (p.zeta * tau_bh)
        q = replace(p, lambda1=(lam, lam, p.lambda1[2]), lambda2=(lam, lam, p.lambda2[2]))
        if passes(q, models, need_s):
            return q
    return p


@functools.lru_cache(maxsize=128)  # pure: a mission loaded again is designed once
def design(base: ControllerParams, inner: InnerLoop, *, m_min_kg: float, m_max_kg: float,
           m_nominal_kg: float, bbar_m_s2: float, j_nominal_kg_m2: Vec3,
           acc_peak_ned_m_s2: Vec3, max_rate_rad_s: float, mass_tau_s: float | None = None,
           disturbance_tau_s: float | None = None, drag_max_1_s: float = 0.0,
           speed_m_s: float = 0.0) -> Design:
    """Search ``delta`` upwards from the sampling limit; the first candidate whose worst
    corner keeps the required delay margin wins (rule 1-5 of the module docstring)."""
    g = base.g_m_s2
    out = base.output
    need = required_margin_s(inner, out)
    delta0 = max(1.5 * 0.69 * g / inner.rate_hz, 0.03, 0.5 * g * inner.tau_in_s(out))
    tried: list[tuple[float, float]] = []
    for zeta in ZETAS:
        delta = delta0
        while delta <= DELTA_MAX:
            p, w_att, w_pos, tau_m, tau_b = gains_for_delta(
                base, delta, inner, m_nominal_kg, bbar_m_s2, j_nominal_kg_m2, max_rate_rad_s,
                mass_tau_s, disturbance_tau_s, g, drag_max_1_s, speed_m_s, zeta)
            models = loop_models(p, inner, (m_min_kg, m_max_kg), j_nominal_kg_m2,
                                 acc_peak_ned_m_s2, g)
            if out == "rate":
                cands = [0.0, 1.0 / inner.rate_pid[0], 1.0 / inner.rate_pid[0]
                         + inner.actuator_tau_s]
                hover = replace(models[0], latency_s=models[0].latency_s + need)
                scored = [(linearize(replace(p, tau_ff_s=tf), hover).rho, tf) for tf in cands]
                p = replace(p, tau_ff_s=min(scored)[1])
            ok = passes(p, models, need)
            tried.append((delta, 1.0 if ok else 0.0))
            if ok and disturbance_tau_s is None:
                p = faster_horizontal_b(p, models, need, tau_m)
            if ok:
                wm = worst_margin(p, models, max(4.0 * need, 0.05))
                return Design(p, w_att, w_pos, inner.tau_in_s(out), wm, need, tau_m, tau_b,
                              tuple(tried))
            delta *= DELTA_STEP
    zetas = ", ".join(f"{z:g}" for z in ZETAS)
    why = (f"no delta up to {DELTA_MAX:g} m/s (zeta {zetas}) keeps the loop stable with "
           f"{need * 1e3:.1f} ms "
           f"of extra delay at every corner (mass {m_min_kg:g}-{m_max_kg:g} kg, hover and "
           f"the plan's peak acceleration) with actuator_tau_s {inner.actuator_tau_s:g} s, "
           f"rate loop kp/ki/kd {'/'.join(f'{x:g}' for x in inner.rate_pid)}, latency "
           f"{inner.latency_s:g} s at {inner.rate_hz:g} Hz ({out} output)")
    return Design(None, math.nan, math.nan, inner.tau_in_s(out), 0.0, need, math.nan,
                  math.nan, tuple(tried), why)
