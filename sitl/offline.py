"""Closed-loop simulation with no sockets: controller, trajectory and plant in one loop.

One loop owns time (rotorpy's contract)::

    ref = trajectory.update(t); cmd, status = controller.step(state, ref, dt_c); plant.step(...)

The controller samples at its own rate and its command is held (zero-order
hold) over the physics steps in between. In rate output the emulated
autopilot's rate loop (``sitl.rate_loop``) turns the rate setpoint into
torques at the physics rate, as the SITL server does.

:func:`simulate_continuous` instead evaluates the law inside every RK4 stage,
with the estimates integrated as ODE states: the continuous-time closed loop
of Theorem 2, used to check ``dV/dt = (23)``.
"""

from __future__ import annotations

import math
import time
from typing import Any

from offboard.config import Mission
from offboard.control.backstepping import BacksteppingController, PlantTruth
from offboard.control.base import Controller
from offboard.control.factory import make_controller
from offboard.record import CSV_COLUMNS, FlightRecord, add_row, thrust_bounds
from offboard.summary import expected_offset_m, summarize
from offboard.trajectory import Trajectory, from_config
from offboard.types import RateCommand, TorqueCommand, VehicleState
from sitl.dynamics import OMEGA, POS, ROT, STATE_LEN, VEL, Plant, derivative, orthonormalize
from sitl.plantconfig import PlantConfig
from sitl.rate_loop import RateLoop


def simulate(mission: Mission, plant_cfg: PlantConfig, *, duration_s: float | None = None,
             controller: Controller | None = None,
             trajectory: Trajectory | None = None) -> FlightRecord:
    """Fly ``mission`` against ``plant_cfg`` offline; every controller tick is recorded."""
    duration = mission.duration_s if duration_s is None else duration_s
    traj = trajectory or from_config(mission.trajectory)
    ctrl = controller or make_controller(mission)
    params = ctrl.params
    plant = Plant(plant_cfg.params, s=plant_cfg.initial_state)
    rate_loop = RateLoop(plant_cfg.rate_loop) if params.output == "rate" else None
    dt_p = 1.0 / plant_cfg.physics_rate_hz
    dt_c = 1.0 / mission.rate_hz
    tmin, tmax = plant_cfg.params.thrust_min_n, plant_cfg.params.thrust_max_n
    rec = FlightRecord()
    clips = 0
    exit_reason = "completed"
    n_ticks = int(round(duration * mission.rate_hz))
    wall0 = time.perf_counter()
    t_next = 0.0
    cmd: TorqueCommand | RateCommand
    for k in range(n_ticks + 1):
        st = plant.vehicle_state()
        ref = traj.update(st.t_s)
        cmd, status = ctrl.step(st, ref, dt_c)
        thrust = cmd.thrust_n
        z = status.z1
        if not math.isfinite(thrust) or z[0] * z[0] + z[1] * z[1] + z[2] * z[2] > 1e4:
            add_row(rec, st, ref.pos_ned_m, cmd, status, plant.mass_kg)
            exit_reason = "diverged"
            break
        if thrust < tmin or thrust > tmax:
            clips += 1
        add_row(rec, st, ref.pos_ned_m, cmd, status, plant.mass_kg)
        if k == n_ticks:
            break
        t_next = (k + 1) * dt_c
        if rate_loop is None:
            tau = cmd.torque_frd_nm  # type: ignore[union-attr]
            while plant.t_s < t_next - 1e-9:
                plant.step(thrust, tau, dt_p)
        else:
            w_sp = cmd.omega_frd_rad_s  # type: ignore[union-attr]
            while plant.t_s < t_next - 1e-9:
                tau = rate_loop.update(plant.s[OMEGA], w_sp, dt_p)
                plant.step(thrust, tau, dt_p)
    wall = time.perf_counter() - wall0
    bp, br = thrust_bounds(params, traj, 0.0, duration)
    rec.summary = summarize(
        rec, duration, mission.rate_hz, params.output, bp, br, clips, exit_reason,
        m_bounds_kg=(params.m_min_kg, params.m_max_kg),
        rate_clip_rad_s=params.rate_clip_rad_s if params.output == "rate" else None,
        limits=mission.verdict, offset_m=expected_offset_m(params))
    rec.summary["wall_s"] = wall
    rec.summary["realtime_factor"] = rec.summary["duration_s"] / wall if wall > 0 else None
    rec.summary["physics_rate_hz"] = plant_cfg.physics_rate_hz
    rec.summary["delta"] = params.delta
    rec.summary["steady_offset_formula_m"] = params.steady_offset_m()
    return rec


def simulate_continuous(mission: Mission, plant_cfg: PlantConfig, duration_s: float,
                        dt_s: float = 2e-4) -> dict[str, list[float]]:
    """Continuous-time closed loop (torque output): law evaluated in every RK4 stage.

    Returns samples of ``t``, ``V`` (with the plant's true parameters) and the
    right-hand side of (23). Needs a plant without events or actuator lag.
    """
    p = mission.controller
    if p.output != "torque":
        raise ValueError("the continuous-time check needs torque output")
    pp = plant_cfg.params
    if (pp.events or pp.motor_tau_s > 0.0 or pp.actuator_model != "lag" or pp.cmd_delay_s > 0.0
            or pp.thrust_sag_frac > 0.0 or any(d != 0.0 for d in pp.drag_n_s_m)):
        raise ValueError("the continuous-time check needs an event-free plant with ideal "
                         "actuators (model lag, no lag, delay, sag or drag)")
    truth = PlantTruth(pp.mass_kg, pp.j_kg_m2, pp.b_v_m_s2)
    ctrl = make_controller(mission)
    if not isinstance(ctrl, BacksteppingController):
        raise ValueError("the continuous-time check is the backstepping law's (controller.kind)")
    traj = from_config(mission.trajectory)
    m, j, b, g = pp.mass_kg, pp.j_kg_m2, pp.b_v_m_s2, pp.g_m_s2

    def vstate(t: float, x: tuple[float, ...]) -> VehicleState:
        return VehicleState(t, x[POS], x[VEL], x[ROT], x[OMEGA])  # type: ignore[arg-type]

    def f(t: float, x: tuple[float, ...]) -> tuple[tuple[float, ...], float]:
        st = vstate(t, x)
        est = x[STATE_LEN:]
        cmd, est_dot, status = ctrl.evaluate(st, traj.update(t), est)  # type: ignore[arg-type]
        dx = derivative(x[:STATE_LEN], cmd.thrust_n, cmd.torque_frd_nm, m, j, b, g)  # type: ignore
        return dx + est_dot, status.vdot_rhs

    x = tuple(plant_cfg.initial_state) + tuple(p.initial_estimates())
    out: dict[str, list[float]] = {"t": [], "V": [], "rhs": []}
    n = int(round(duration_s / dt_s))
    t = 0.0
    for _ in range(n + 1):
        k1, rhs = f(t, x)
        out["t"].append(t)
        est = x[STATE_LEN:]
        out["V"].append(ctrl.lyapunov(vstate(t, x), traj.update(t), est, truth))
        out["rhs"].append(rhs)
        h = 0.5 * dt_s
        k2, _ = f(t + h, tuple(a + h * d for a, d in zip(x, k1)))
        k3, _ = f(t + h, tuple(a + h * d for a, d in zip(x, k2)))
        k4, _ = f(t + dt_s, tuple(a + dt_s * d for a, d in zip(x, k3)))
        c = dt_s / 6.0
        xn = [a + c * (d1 + 2 * d2 + 2 * d3 + d4) for a, d1, d2, d3, d4 in zip(x, k1, k2, k3, k4)]
        xn[ROT] = orthonormalize(xn[ROT])
        x = tuple(xn)
        t += dt_s
    return out


def lyapunov_residual(samples: dict[str, list[float]]) -> dict[str, Any]:
    """Central-difference ``dV/dt`` against (23): max residual and max |(23)|."""
    t, v, rhs = samples["t"], samples["V"], samples["rhs"]
    dv, res, tt, rr = [], [], [], []
    for i in range(1, len(t) - 1):
        d = (v[i + 1] - v[i - 1]) / (t[i + 1] - t[i - 1])
        dv.append(d)
        rr.append(rhs[i])
        tt.append(t[i])
        res.append(abs(d - rhs[i]))
    rhs_max = max(abs(x) for x in rr)
    return {"t": tt, "dV": dv, "rhs": rr, "residual_max": max(res), "rhs_max": rhs_max,
            "relative": max(res) / rhs_max if rhs_max > 0 else math.inf}


__all__ = ["CSV_COLUMNS", "FlightRecord", "lyapunov_residual", "simulate", "simulate_continuous"]
