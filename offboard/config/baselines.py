"""The mission keys of the baseline controllers (``controller.kind``, ``controller.se3``,
``controller.cascade``, ``vehicle.m_nominal_kg``; ``docs/baselines.md``) and the records
they build. Kept beside :mod:`offboard.config.mission`, which imports them.
"""

from __future__ import annotations

import math
from typing import Any

from offboard.config.schema import Schema, Spec
from offboard.config.yamlload import cross_check
from offboard.control.cascade import CascadeParams
from offboard.control.se3 import Se3Params

KINDS = ("backstepping", "nonadaptive", "se3", "cascade")


def _f(default: float, lo: float, hi: float, unit: str = "", doc: str = "",
       lo_open: bool = False) -> Spec:
    return Spec("float", default, lo, hi, lo_open=lo_open, unit=unit, doc=doc)


def _v3(default: tuple[float, float, float], lo: float, hi: float, unit: str = "",
        doc: str = "") -> Spec:
    return Spec("vec3", default, lo, hi, unit=unit, doc=doc)


KIND_SPEC = Spec("str", None, choices=KINDS, nullable=True,
                 doc="the control law (docs/baselines.md); null: backstepping, or nonadaptive "
                     "with the deprecated controller.adaptive: false")
ADAPTIVE_SPEC = Spec("bool", None, nullable=True,
                     doc="deprecated alias of controller.kind: false = nonadaptive, "
                         "true = backstepping")
M_NOMINAL_SPEC = Spec("float", None, 0.0, 1e4, lo_open=True, nullable=True, unit="kg",
                      doc="the mass the baseline laws fly with; null: the middle of "
                          "[m_min_kg, m_max_kg]")

_S = Se3Params()
SE3_SCHEMA: Schema = {
    "kx": _f(_S.kx, 0.0, 1e4, "1/s^2", "position gain per kg of nominal mass", True),
    "kv": _f(_S.kv, 0.0, 1e4, "1/s", "velocity gain per kg of nominal mass", True),
    "kR": _f(_S.kR, 0.0, 1e6, "1/s^2", "attitude gain per kg m^2 of nominal inertia", True),
    "kW": _f(_S.kW, 0.0, 1e5, "1/s", "angular-velocity gain per kg m^2 of inertia", True),
    "kR_rate": _f(_S.kR_rate, 0.0, 1e3, "1/s", "rate output: body rate per unit eR", True),
}

_C = CascadeParams()
CASCADE_SCHEMA: Schema = {
    "xy_p": _f(_C.xy_p, 0.0, 100.0, "1/s", "MPC_XY_P"),
    "z_p": _f(_C.z_p, 0.0, 100.0, "1/s", "MPC_Z_P"),
    "xy_vel_p": _f(_C.xy_vel_p, 0.0, 100.0, "1/s", "MPC_XY_VEL_P_ACC", True),
    "xy_vel_i": _f(_C.xy_vel_i, 0.0, 100.0, "1/s^2", "MPC_XY_VEL_I_ACC"),
    "xy_vel_d": _f(_C.xy_vel_d, 0.0, 10.0, "", "MPC_XY_VEL_D_ACC"),
    "z_vel_p": _f(_C.z_vel_p, 0.0, 100.0, "1/s", "MPC_Z_VEL_P_ACC"),
    "z_vel_i": _f(_C.z_vel_i, 0.0, 100.0, "1/s^2", "MPC_Z_VEL_I_ACC"),
    "z_vel_d": _f(_C.z_vel_d, 0.0, 10.0, "", "MPC_Z_VEL_D_ACC"),
    "vel_d_lp_hz": _f(_C.vel_d_lp_hz, 0.0, 1000.0, "Hz", "MPC_VELD_LP (0: no filter)"),
    "xy_vel_max_m_s": _f(_C.xy_vel_max_m_s, 0.0, 100.0, "m/s", "MPC_XY_VEL_MAX", True),
    "z_vel_max_up_m_s": _f(_C.z_vel_max_up_m_s, 0.0, 100.0, "m/s", "MPC_Z_VEL_MAX_UP", True),
    "z_vel_max_dn_m_s": _f(_C.z_vel_max_dn_m_s, 0.0, 100.0, "m/s", "MPC_Z_VEL_MAX_DN", True),
    "tilt_max_deg": _f(45.0, 0.0, 89.0, "deg", "MPC_TILTMAX_AIR", True),
    "thr_hover": _f(_C.thr_hover, 0.05, 0.95, "", "MPC_THR_HOVER, used without "
                    "vehicle.thrust_max_n: the thrust at 1.0 is m_nominal g / thr_hover"),
    "thr_min": _f(_C.thr_min, 0.0, 1.0, "", "MPC_THR_MIN"),
    "thr_max": _f(_C.thr_max, 0.0, 1.0, "", "MPC_THR_MAX", True),
    "thr_xy_margin": _f(_C.thr_xy_margin, 0.0, 0.5, "", "MPC_THR_XY_MARG"),
    "att_p": _v3(_C.att_p, 0.0, 100.0, "1/s", "MC_ROLL_P, MC_PITCH_P, MC_YAW_P"),
    "yaw_weight": _f(_C.yaw_weight, 0.0, 1.0, "", "MC_YAW_WEIGHT"),
    "rate_max_deg_s": _v3((220.0, 220.0, 200.0), 1.0, 1e4, "deg/s",
                          "MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX"),
    "rate_p": _v3(_C.rate_p, 0.0, 1e4, "1/s", "rate PID (torque output), angular accel."),
    "rate_i": _v3(_C.rate_i, 0.0, 1e4, "1/s^2", "rate PID integral gain"),
    "rate_d": _v3(_C.rate_d, 0.0, 100.0, "", "rate PID derivative gain"),
    "rate_int_lim": _v3(_C.rate_int_lim, 0.0, 1e4, "rad/s^2", "rate integrator limit"),
}

# the controller section's keys of the baselines, in this order
CONTROLLER_KEYS: Schema = {"kind": KIND_SPEC, "adaptive": ADAPTIVE_SPEC, "se3": SE3_SCHEMA,
                           "cascade": CASCADE_SCHEMA}


def resolve_kind(c: dict[str, Any], file: str) -> str:
    """``controller.kind``, with the deprecated ``controller.adaptive`` as its alias."""
    kind, adaptive = c["kind"], c["adaptive"]
    if adaptive is None:
        return str(kind or "backstepping")
    alias = "backstepping" if adaptive else "nonadaptive"
    cross_check(file, "controller.adaptive", adaptive, kind in (None, alias),
                f"is the deprecated alias of controller.kind ({str(adaptive).lower()} = "
                f"{alias!r}) and contradicts controller.kind = {kind!r}: remove it")
    return alias


def nominal_mass(v: dict[str, Any], file: str) -> float:
    """``vehicle.m_nominal_kg``, null: the middle of the mass range; inside that range."""
    m = v["m_nominal_kg"]
    lo, hi = v["m_min_kg"], v["m_max_kg"]
    if m is None:
        return 0.5 * (lo + hi)
    cross_check(file, "vehicle.m_nominal_kg", m, lo <= m <= hi,
                f"must lie in [m_min_kg, m_max_kg] = [{lo:g}, {hi:g}] kg")
    return float(m)


def build_baseline(kind: str, c: dict[str, Any], m_nominal_kg: float,
                   j_nominal_kg_m2: tuple[float, float, float],
                   thrust_max_n: float | None) -> Se3Params | CascadeParams | None:
    """The gains of ``kind`` (None for the backstepping laws)."""
    if kind == "se3":
        return Se3Params(**c["se3"], m_nominal_kg=m_nominal_kg,
                         j_nominal_kg_m2=j_nominal_kg_m2)
    if kind == "cascade":
        d = dict(c["cascade"])
        tilt = math.radians(d.pop("tilt_max_deg"))
        rx, ry, rz = (math.radians(x) for x in d.pop("rate_max_deg_s"))
        return CascadeParams(**d, tilt_max_rad=tilt, rate_max_rad_s=(rx, ry, rz),
                             m_nominal_kg=m_nominal_kg, j_nominal_kg_m2=j_nominal_kg_m2,
                             thrust_max_n=thrust_max_n)
    return None
