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
from dataclasses import dataclass, field
from typing import Any

from offboard.config import Mission
from offboard.control.backstepping import BacksteppingController, ControllerParams, PlantTruth
from offboard.trajectory import Trajectory, from_config, max_gravity_minus_acc
from offboard.types import RateCommand, TorqueCommand, VehicleState
from sitl.dynamics import Plant, derivative, orthonormalize
from sitl.plantconfig import PlantConfig
from sitl.rate_loop import RateLoop

CSV_COLUMNS = (
    "t_s", "x_m", "y_m", "z_m", "xd_m", "yd_m", "zd_m", "err_m",
    "vx_m_s", "vy_m_s", "vz_m_s", "roll_rad", "pitch_rad", "yaw_rad",
    "p_rad_s", "q_rad_s", "r_rad_s", "thrust_n", "thrust_bound_paper_n",
    "thrust_bound_rigorous_n", "tau_x_nm", "tau_y_nm", "tau_z_nm",
    "wx_cmd_rad_s", "wy_cmd_rad_s", "wz_cmd_rad_s", "m_hat_kg", "m_true_kg",
    "b1x_hat_m_s2", "b1y_hat_m_s2", "b1z_hat_m_s2", "j1_hat_kg_m2", "j2_hat_kg_m2",
    "z3a", "z3b", "vdot_rhs",
)


@dataclass
class FlightRecord:
    """Per-tick samples (columns of ``flight.csv``) and the summary."""

    columns: dict[str, list[float]] = field(default_factory=lambda: {c: [] for c in CSV_COLUMNS})
    summary: dict[str, Any] = field(default_factory=dict)


def _row(rec: FlightRecord, st: VehicleState, ref_pos: tuple[float, float, float],
         cmd: TorqueCommand | RateCommand, status: Any, m_true: float) -> None:
    r = st.rot_body_to_ned
    c = rec.columns
    ex = st.pos_ned_m[0] - ref_pos[0]
    ey = st.pos_ned_m[1] - ref_pos[1]
    ez = st.pos_ned_m[2] - ref_pos[2]
    c["t_s"].append(st.t_s)
    c["x_m"].append(st.pos_ned_m[0])
    c["y_m"].append(st.pos_ned_m[1])
    c["z_m"].append(st.pos_ned_m[2])
    c["xd_m"].append(ref_pos[0])
    c["yd_m"].append(ref_pos[1])
    c["zd_m"].append(ref_pos[2])
    c["err_m"].append(math.sqrt(ex * ex + ey * ey + ez * ez))  # against the true reference
    c["vx_m_s"].append(st.vel_ned_m_s[0])
    c["vy_m_s"].append(st.vel_ned_m_s[1])
    c["vz_m_s"].append(st.vel_ned_m_s[2])
    c["roll_rad"].append(math.atan2(r[7], r[8]))
    c["pitch_rad"].append(-math.asin(max(-1.0, min(1.0, r[6]))))
    c["yaw_rad"].append(math.atan2(r[3], r[0]))
    c["p_rad_s"].append(st.omega_frd_rad_s[0])
    c["q_rad_s"].append(st.omega_frd_rad_s[1])
    c["r_rad_s"].append(st.omega_frd_rad_s[2])
    c["thrust_n"].append(cmd.thrust_n)
    c["thrust_bound_paper_n"].append(status.thrust_bound_paper_n)
    c["thrust_bound_rigorous_n"].append(status.thrust_bound_rigorous_n)
    if isinstance(cmd, TorqueCommand):
        tau, wc = cmd.torque_frd_nm, (math.nan, math.nan, math.nan)
    else:
        tau, wc = (math.nan, math.nan, math.nan), cmd.omega_frd_rad_s
    c["tau_x_nm"].append(tau[0])
    c["tau_y_nm"].append(tau[1])
    c["tau_z_nm"].append(tau[2])
    c["wx_cmd_rad_s"].append(wc[0])
    c["wy_cmd_rad_s"].append(wc[1])
    c["wz_cmd_rad_s"].append(wc[2])
    c["m_hat_kg"].append(status.m_hat_kg)
    c["m_true_kg"].append(m_true)
    b = status.b1_hat_m_s2
    c["b1x_hat_m_s2"].append(b[0])
    c["b1y_hat_m_s2"].append(b[1])
    c["b1z_hat_m_s2"].append(b[2])
    c["j1_hat_kg_m2"].append(status.j_hat_kg_m2[0])
    c["j2_hat_kg_m2"].append(status.j_hat_kg_m2[1])
    c["z3a"].append(status.z3[0])
    c["z3b"].append(status.z3[1])
    c["vdot_rhs"].append(status.vdot_rhs)


def thrust_bounds(params: ControllerParams, traj: Trajectory, t0_s: float, t1_s: float
                  ) -> tuple[float, float]:
    """Eq. (28) and the rigorous bound, with sup over the trajectory's ``||g u3 - pd''||``."""
    m = max_gravity_minus_acc(traj, t0_s, t1_s, params.g_m_s2, n=4000)
    return (params.thrust_bound_paper_n(m["inf_norm"]),
            params.thrust_bound_rigorous_n(m["two_norm"]))


def summarize(rec: FlightRecord, duration_s: float, rate_hz: float, output: str,
              bound_paper: float, bound_rigorous: float, thrust_clips: int, exit_reason: str,
              conv_threshold_m: float = 0.1, steady_window_s: float = 10.0) -> dict[str, Any]:
    """The flight summary of ``summary.json`` (issue: offline simulator)."""
    c = rec.columns
    t, err, thrust = c["t_s"], c["err_m"], c["thrust_n"]
    if not t:
        return {"duration_s": 0.0, "exit_reason": exit_reason}
    t_end = t[-1]
    ss = [e for tt, e in zip(t, err) if tt >= t_end - steady_window_s]
    t_conv = None
    if err[-1] < conv_threshold_m:
        t_conv = 0.0
        for i in range(len(err) - 1, -1, -1):
            if err[i] >= conv_threshold_m:
                t_conv = t[i + 1] if i + 1 < len(t) else None
                break
    finite_thrust = [x for x in thrust if math.isfinite(x)]
    return {
        "duration_s": round(t_end, 6),
        "duration_planned_s": duration_s,
        "controller_rate_hz": rate_hz,
        "output": output,
        "ss_mean_err_m": sum(ss) / len(ss),
        "ss_max_err_m": max(ss),
        "max_err_m": max(err),
        "t_conv_s": t_conv,
        "max_thrust_n": max(finite_thrust) if finite_thrust else None,
        "min_thrust_n": min(finite_thrust) if finite_thrust else None,
        "thrust_bound_paper_n": bound_paper,
        "thrust_bound_rigorous_n": bound_rigorous,
        "thrust_within_paper_bound": bool(finite_thrust) and max(finite_thrust) <= bound_paper,
        "thrust_within_rigorous_bound": bool(finite_thrust)
        and max(finite_thrust) <= bound_rigorous,
        "thrust_clips": thrust_clips,
        "m_hat_final_kg": c["m_hat_kg"][-1],
        "m_true_final_kg": c["m_true_kg"][-1],
        "exit_reason": exit_reason,
    }


def simulate(mission: Mission, plant_cfg: PlantConfig, *, duration_s: float | None = None,
             controller: BacksteppingController | None = None,
             trajectory: Trajectory | None = None) -> FlightRecord:
    """Fly ``mission`` against ``plant_cfg`` offline; every controller tick is recorded."""
    duration = mission.duration_s if duration_s is None else duration_s
    traj = trajectory or from_config(mission.trajectory)
    ctrl = controller or BacksteppingController(mission.controller)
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
        if not math.isfinite(thrust) or abs(status.z1[0]) + abs(status.z1[1]) > 1e4:
            _row(rec, st, ref.pos_ned_m, cmd, status, plant.mass_kg)
            exit_reason = "diverged"
            break
        if thrust < tmin or thrust > tmax:
            clips += 1
        _row(rec, st, ref.pos_ned_m, cmd, status, plant.mass_kg)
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
                s = plant.s
                tau = rate_loop.update((s[15], s[16], s[17]), w_sp, dt_p)
                plant.step(thrust, tau, dt_p)
    wall = time.perf_counter() - wall0
    bp, br = thrust_bounds(params, traj, 0.0, duration)
    rec.summary = summarize(rec, duration, mission.rate_hz, params.output, bp, br, clips,
                            exit_reason)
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
    if pp.events or pp.motor_tau_s > 0.0:
        raise ValueError("the continuous-time check needs an event-free plant with ideal actuators")
    truth = PlantTruth(pp.mass_kg, pp.j_kg_m2, pp.b_v_m_s2)
    ctrl = BacksteppingController(p)
    traj = from_config(mission.trajectory)
    m, j, b, g = pp.mass_kg, pp.j_kg_m2, pp.b_v_m_s2, pp.g_m_s2

    def vstate(t: float, x: tuple[float, ...]) -> VehicleState:
        return VehicleState(t, (x[0], x[1], x[2]), (x[3], x[4], x[5]),
                            tuple(x[6:15]), (x[15], x[16], x[17]))  # type: ignore[arg-type]

    def f(t: float, x: tuple[float, ...]) -> tuple[tuple[float, ...], float]:
        st = vstate(t, x)
        cmd, est_dot, status = ctrl.evaluate(st, traj.update(t), x[18:])  # type: ignore[arg-type]
        dx = derivative(x[:18], cmd.thrust_n, cmd.torque_frd_nm, m, j, b, g)  # type: ignore
        return dx + est_dot, status.vdot_rhs

    x = tuple(plant_cfg.initial_state) + tuple(p.initial_estimates())
    out: dict[str, list[float]] = {"t": [], "V": [], "rhs": []}
    n = int(round(duration_s / dt_s))
    t = 0.0
    for _ in range(n + 1):
        k1, rhs = f(t, x)
        out["t"].append(t)
        out["V"].append(ctrl.lyapunov(vstate(t, x), traj.update(t), x[18:], truth))  # type: ignore
        out["rhs"].append(rhs)
        h = 0.5 * dt_s
        k2, _ = f(t + h, tuple(a + h * d for a, d in zip(x, k1)))
        k3, _ = f(t + h, tuple(a + h * d for a, d in zip(x, k2)))
        k4, _ = f(t + dt_s, tuple(a + dt_s * d for a, d in zip(x, k3)))
        c = dt_s / 6.0
        xn = [a + c * (d1 + 2 * d2 + 2 * d3 + d4) for a, d1, d2, d3, d4 in zip(x, k1, k2, k3, k4)]
        xn[6:15] = orthonormalize(xn[6:15])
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
