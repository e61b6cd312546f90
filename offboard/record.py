"""Flight records: the per-tick columns of ``flight.csv``.

Shared by the offline simulator and the live runner, so both write the same
files with the same meaning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from offboard.control.backstepping import ControllerParams
from offboard.geometry import rot_to_euler
from offboard.trajectory import Trajectory, max_gravity_minus_acc
from offboard.types import RateCommand, TorqueCommand, VehicleState

CSV_COLUMNS = (
    "t_s", "x_m", "y_m", "z_m", "xd_m", "yd_m", "zd_m", "err_m",
    "vx_m_s", "vy_m_s", "vz_m_s", "roll_rad", "pitch_rad", "yaw_rad",
    "p_rad_s", "q_rad_s", "r_rad_s", "thrust_n", "thrust_bound_paper_n",
    "thrust_bound_rigorous_n", "tau_x_nm", "tau_y_nm", "tau_z_nm",
    "wx_cmd_rad_s", "wy_cmd_rad_s", "wz_cmd_rad_s", "m_hat_kg", "m_true_kg",
    "b1x_hat_m_s2", "b1y_hat_m_s2", "b1z_hat_m_s2", "j1_hat_kg_m2", "j2_hat_kg_m2",
    "z3a", "z3b", "vdot_rhs",
)

Row = tuple[float, ...]
"""One row of ``flight.csv`` (:data:`CSV_COLUMNS` order, link columns may follow)."""


@dataclass
class FlightRecord:
    """Per-tick samples (columns of ``flight.csv``) and the summary."""

    columns: dict[str, list[float]] = field(default_factory=lambda: {c: [] for c in CSV_COLUMNS})
    summary: dict[str, Any] = field(default_factory=dict)


def make_row(st: VehicleState, ref_pos: tuple[float, float, float],
             cmd: TorqueCommand | RateCommand, status: Any, m_true: float) -> Row:
    """One row of ``flight.csv``, in :data:`CSV_COLUMNS` order."""
    r = st.rot_body_to_ned
    px, py, pz = st.pos_ned_m
    xd, yd, zd = ref_pos
    ex, ey, ez = px - xd, py - yd, pz - zd
    vx, vy, vz = st.vel_ned_m_s
    p, q, rr = st.omega_frd_rad_s
    nan = math.nan
    if isinstance(cmd, TorqueCommand):
        tx, ty, tz = cmd.torque_frd_nm
        wx = wy = wz = nan
    else:
        tx = ty = tz = nan
        wx, wy, wz = cmd.omega_frd_rad_s
    b = status.b1_hat_m_s2
    jh = status.j_hat_kg_m2
    z3 = status.z3
    return (
        st.t_s, px, py, pz, xd, yd, zd,
        math.sqrt(ex * ex + ey * ey + ez * ez),  # against the true reference
        vx, vy, vz,
        *rot_to_euler(r),
        p, q, rr, cmd.thrust_n, status.thrust_bound_paper_n, status.thrust_bound_rigorous_n,
        tx, ty, tz, wx, wy, wz, status.m_hat_kg, m_true, b[0], b[1], b[2], jh[0], jh[1],
        z3[0], z3[1], status.vdot_rhs,
    )


def add_row(rec: FlightRecord, st: VehicleState, ref_pos: tuple[float, float, float],
            cmd: TorqueCommand | RateCommand, status: Any, m_true: float) -> None:
    """Append one tick to the record's columns."""
    c = rec.columns
    for name, v in zip(CSV_COLUMNS, make_row(st, ref_pos, cmd, status, m_true)):
        c[name].append(v)


def columns_from_rows(names: tuple[str, ...], rows: list[Row]) -> dict[str, list[float]]:
    """Rows (tuples in ``names`` order) -> columns."""
    if not rows:
        return {n: [] for n in names}
    return {n: list(col) for n, col in zip(names, zip(*rows))}


def thrust_bounds(params: ControllerParams, traj: Trajectory, t0_s: float, t1_s: float
                  ) -> tuple[float, float]:
    """Eq. (28) and the rigorous bound, with sup over the trajectory's ``||g u3 - pd''||``."""
    m = max_gravity_minus_acc(traj, t0_s, t1_s, params.g_m_s2, n=4000)
    return (params.thrust_bound_paper_n(m["inf_norm"]),
            params.thrust_bound_rigorous_n(m["two_norm"]))
