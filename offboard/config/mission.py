"""The mission schema (what a companion can know) and its typed records.

One cohesive file: the schema of every mission key sits next to the frozen dataclass it
builds and the cross-key rules between them, so a reader finds a key's range, default,
unit and meaning in one place.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import offboard.config.baselines as bl
from offboard.config.schema import (
    REQUIRED,
    ConfigError,
    Schema,
    Spec,
    validate,
)
from offboard.config.yamlload import cross_check, load
from offboard.thrustcurve import ThrustCurve


def _f(default: Any = REQUIRED, lo: float | None = None, hi: float | None = None, *,
       lo_open: bool = False, hi_open: bool = False, unit: str = "", nullable: bool = False,
       doc: str = "") -> Spec:
    return Spec("float", default, lo, hi, lo_open, hi_open, None, nullable, unit, doc)


def _v3(default: Any = REQUIRED, lo: float | None = None, hi: float | None = None, *,
        lo_open: bool = False, unit: str = "") -> Spec:
    return Spec("vec3", default, lo, hi, lo_open, False, None, False, unit)


def _choice(default: Any, *choices: Any) -> Spec:
    return Spec("str", default, choices=tuple(choices))


TRAJECTORY_SCHEMAS: dict[str, Schema] = {
    "lissajous": {
        "type": _choice(REQUIRED, "lissajous"),
        "ax_m": _f(2.0, 0.0, 1000.0, unit="m"),
        "ay_m": _f(2.0, 0.0, 1000.0, unit="m"),
        "az_m": _f(-1.5, -1000.0, 1000.0, unit="m"),
        "wx_rad_s": _f(0.3, 0.0, 20.0, unit="rad/s"),
        "wy_rad_s": _f(0.2, 0.0, 20.0, unit="rad/s"),
        "phase_x_rad": _f(math.pi / 2, -10.0, 10.0, unit="rad"),
        "phase_y_rad": _f(0.0, -10.0, 10.0, unit="rad"),
        "tilt_rad": _f(math.pi / 20, -math.pi, math.pi, unit="rad"),
        "center_ned_m": _v3((0.0, 0.0, 0.0), -1e4, 1e4, unit="m"),
    },
    "hover": {
        "type": _choice(REQUIRED, "hover"),
        "pos_ned_m": _v3(REQUIRED, -1e4, 1e4, unit="m"),
        "yaw_rad": _f(0.0, -math.pi, math.pi, unit="rad"),
    },
    "circle": {
        "type": _choice(REQUIRED, "circle"),
        "center_ned_m": _v3(REQUIRED, -1e4, 1e4, unit="m"),
        "radius_m": _f(REQUIRED, 0.0, 1000.0, lo_open=True, unit="m"),
        "omega_rad_s": _f(REQUIRED, -20.0, 20.0, unit="rad/s"),
        "phase_rad": _f(0.0, -10.0, 10.0, unit="rad"),
    },
    "figure_eight": {
        "type": _choice(REQUIRED, "figure_eight"),
        "center_ned_m": _v3(REQUIRED, -1e4, 1e4, unit="m"),
        "ax_m": _f(REQUIRED, 0.0, 1000.0, lo_open=True, unit="m"),
        "ay_m": _f(REQUIRED, 0.0, 1000.0, lo_open=True, unit="m"),
        "omega_rad_s": _f(REQUIRED, 0.0, 20.0, lo_open=True, unit="rad/s"),
    },
    "polynomial": {
        "type": _choice(REQUIRED, "polynomial"),
        "waypoints_ned_m": Spec("points", REQUIRED, unit="m"),
        "times_s": Spec("floats", REQUIRED, 0.0, 1e6, unit="s"),
    },
}


def validate_trajectory(doc: Any, file: str, prefix: str = "trajectory.") -> dict[str, Any]:
    """Validate a trajectory section against the schema of its ``type``."""
    where = prefix.rstrip(".")
    if not isinstance(doc, dict):
        raise ConfigError(file, where, doc, "must be a mapping with a 'type' key")
    kind = doc.get("type", REQUIRED)
    if kind not in TRAJECTORY_SCHEMAS:
        close = difflib.get_close_matches(str(kind), list(TRAJECTORY_SCHEMAS), 1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(
            file, prefix + "type", kind,
            f"must be one of {', '.join(TRAJECTORY_SCHEMAS)}{hint}",
        )
    data = validate(doc, TRAJECTORY_SCHEMAS[kind], file, prefix)
    if kind == "polynomial":
        wps, times = data["waypoints_ned_m"], data["times_s"]
        cross_check(file, prefix + "times_s", list(times), len(times) == len(wps),
                    f"must have one time per waypoint ({len(wps)} waypoints)")
        cross_check(file, prefix + "times_s", list(times), len(times) >= 2,
                    "needs at least 2 waypoints and times")
        ok = all(b > a for a, b in zip(times, times[1:]))
        cross_check(file, prefix + "times_s", list(times), ok, "must be strictly increasing")
    return data


CONTROLLER_SCHEMA: Schema = {
    "output": _choice("torque", "torque", "rate"),
    # auto: k1 k2 k3 zeta sigma_max delta, the adaptation rates, tau_ff, the clip and the
    # bias compensation designed from the vehicle section (offboard.design, docs/design.md)
    "gains": _choice("explicit", "explicit", "auto"),
    "rate_hz": _f(250.0, 1.0, 10000.0, unit="Hz"),
    "k1": _f(5.0, 0.0, 1e3, lo_open=True),
    "k2": _f(3.0, 0.0, 1e3, lo_open=True),
    "k3": _f(4.0, 0.0, 1e3, lo_open=True),
    "zeta": _f(0.5, 0.0, 1e3, lo_open=True),
    "sigma_max": _f(1.5, 0.0, 1e3, lo_open=True, unit="m/s^2"),
    "delta": _f(0.05, 0.0, 10.0, lo_open=True, unit="m/s"),
    "g_m_s2": _f(9.8, 0.0, 100.0, lo_open=True, unit="m/s^2"),
    **bl.CONTROLLER_KEYS,  # kind, adaptive (its deprecated alias), se3, cascade
    "adaptation": {
        "gamma1": _f(0.8, 0.0, 1e6),
        "gamma2": _f(0.01, 0.0, 1e6),
        "lambda1": _v3((0.01, 0.01, 0.01), 0.0, 1e6),
        "lambda2": _v3((0.01, 0.01, 0.01), 0.0, 1e6),
        "gamma_beta": Spec("vec2", (0.01, 0.01), 0.0, 1e6),
        # gains: auto: scale-free rates (null: the design rule's default)
        "mass_tau_s": _f(None, 0.0, 1e4, lo_open=True, unit="s", nullable=True,
                         doc="time constant of the mass estimate about hover"),
        "disturbance_tau_s": _f(None, 0.0, 1e6, lo_open=True, unit="s", nullable=True,
                                doc="time constant of the disturbance estimate (default "
                                    "max(60 s, 30 mass_tau_s); horizontally the faster of "
                                    "max(5 s, 3 mass_tau_s) and max(15 s, 10 mass_tau_s) "
                                    "that keeps the margins, else the same; given: all axes)"),
    },
    "initial": {
        "m_hat_kg": _f(0.15, 0.0, 1e4, lo_open=True, unit="kg"),
        "b_hat_m_s2": _v3((0.0, 0.0, 0.0), -1e3, 1e3, unit="m/s^2"),
        "j_hat_kg_m2": Spec("vec3", None, 0.0, 1e3, lo_open=True, nullable=True, unit="kg m^2"),
    },
    "projection": {
        "eps_delta": _f(0.1, 0.0, 1e3, lo_open=True, unit="1/kg"),
        "eps_b": _f(0.05, 0.0, 1e3, lo_open=True, unit="m/s^2"),
        "eps_beta_frac": _f(0.05, 0.0, 0.9, lo_open=True),
        "j_ratio_min": _f(0.3, 0.0, 1.0, lo_open=True),
        "j_ratio_max": _f(3.0, 1.0, 1e3),
    },
    "rate_output": {
        "clip_rad_s": _f(None, 0.0, 100.0, lo_open=True, unit="rad/s", nullable=True),
        "tau_ff_s": _f(0.0, 0.0, 1.0, unit="s"),
        # predict the state over the link's round trip (offboard.control.predictor):
        # auto = measured by TIMESYNC in real time (none in lockstep), fixed = latency_s
        "latency_compensation": _choice("auto", "auto", "off", "fixed"),
        "latency_s": _f(0.0, 0.0, 0.2, unit="s"),
    },
    "bias_compensation": Spec("bool", False),
    "yaw": {
        "mode": _choice("hold", "none", "hold", "track"),
        "kp": _f(2.0, 0.0, 100.0),
        "kd": _f(3.0, 0.0, 100.0),
    },
}

VEHICLE_SCHEMA: Schema = {
    "m_min_kg": _f(0.1, 0.0, 1e4, lo_open=True, unit="kg"),
    "m_max_kg": _f(0.3, 0.0, 1e4, lo_open=True, unit="kg"),
    "m_nominal_kg": bl.M_NOMINAL_SPEC,
    "bbar_m_s2": _f(1.0, 0.0, 100.0, lo_open=True, unit="m/s^2"),
    "j_nominal_kg_m2": _v3((6.5e-4, 6.5e-4, 1.3e-3), 0.0, 1e3, lo_open=True, unit="kg m^2"),
    "thrust_max_n": _f(None, 0.0, 1e5, lo_open=True, unit="N", nullable=True,
                       doc="the vehicle's maximum collective thrust (normalized thrust 1.0)"),
    "torque_max_nm": Spec("vec3", None, 0.0, 1e3, lo_open=True, nullable=True, unit="N m",
                          doc="body torque at normalized torque 1.0, per axis (roll, pitch, yaw)"),
    "actuator_tau_s": _f(None, 0.0, 2.0, unit="s", nullable=True,
                         doc="motor time constant (thrust and torques follow with this lag)"),
    "rate_loop_tau_s": _f(None, 0.0, 1.0, lo_open=True, unit="s", nullable=True,
                          doc="the autopilot's rate loop as P-only: kp = 1 / rate_loop_tau_s"),
    "drag_max_1_s": _f(1.0, 0.0, 100.0, unit="1/s",
                       doc="bound on linear drag per mass (rotor drag); gains: auto estimates "
                           "it within [0, this] (0: no drag estimate)"),
    "rate_loop_pid": Spec("vec3", None, 0.0, 1e5, nullable=True,
                          doc="the autopilot's roll/pitch rate PID in angular-acceleration "
                              "units: [kp 1/s, ki 1/s^2, kd]"),
    "thrust_curve": {
        "kind": _choice("linear", "linear", "quadratic"),
        "quad_a": _f(1.0, 0.0, 1.0, doc="quadratic share: T = T_max (a u^2 + (1 - a) u)"),
    },
    # hover: thrust_max_n = hover_mass_kg g / the autopilot's hover throttle, read at
    # connection (PX4 MPC_THR_HOVER, ArduCopter MOT_THST_HOVER; docs/autopilot-params.md)
    "thrust_calibration": _choice("none", "none", "hover"),
    "hover_mass_kg": _f(None, 0.0, 1e4, lo_open=True, unit="kg", nullable=True,
                        doc="the mass the hover throttle was tuned or learned at "
                            "(null: m_nominal_kg)"),
}


def _i(default: Any = REQUIRED, lo: float | None = None, hi: float | None = None, *,
       nullable: bool = False, doc: str = "") -> Spec:
    return Spec("int", default, lo, hi, nullable=nullable, doc=doc)


LINK_SCHEMA: Schema = {
    "url": Spec("str", "udpin:127.0.0.1:14540",
                doc="pymavlink connection string: udpin:/udpout:/tcp:HOST:PORT, a serial "
                    "device, or a log file (replay)"),
    "target_sysid": _i(1, 1, 255, doc="system id of the autopilot we fly"),
    "target_compid": _i(1, 0, 255,
                        doc="component id of the autopilot (1 = MAV_COMP_ID_AUTOPILOT1)"),
    "compid": _i(191, 1, 255, doc="our component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER)"),
    "sysid": _i(None, 1, 255, nullable=True,
                doc="our system id; null = the same as the vehicle's (a companion on board)"),
    "heartbeat_timeout_s": _f(5.0, 0.0, 600.0, lo_open=True, unit="s",
                              doc="no HEARTBEAT for this long: no link (at start) / link lost"),
    "signing_key_file": Spec("str", None, nullable=True,
                             doc="MAVLink 2 signing key file (32 bytes, or 64 hex digits)"),
    "latency_s": _f(0.0, 0.0, 1.0, unit="s",
                    doc="expected delay from the state's sample to its setpoint acting "
                        "(the stability check and gains: auto use it)"),
    "velocity_bias_tau_s": _f(None, 0.0, 60.0, lo_open=True, unit="s", nullable=True,
                              doc="estimate the autopilot's velocity bias against the rate of "
                                  "its own position with this time constant and remove it "
                                  "(offboard.control.predictor.VelocityBias; PX4 EKF2 on "
                                  "SIH needs it); null: off"),
    "quiet_streams": Spec("bool", True,
                          doc="turn off, on this link, the telemetry streams the app does not "
                              "read (ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, "
                              "HIGHRES_IMU, ATTITUDE_TARGET): less to parse per tick"),
}

TAKEOFF_SCHEMA: Schema = {
    "duration_s": _f(6.0, 0.0, 600.0, lo_open=True, unit="s",
                     doc="C4 transition from the start point to the trajectory's state at t=0"),
    "hold_s": _f(1.0, 0.0, 60.0, unit="s", doc="hold at the start point after arming"),
    "vertical_s": _f(0.0, 0.0, 600.0, unit="s",
                     doc="first a vertical C4 climb of this long to vertical_m above the start "
                         "(0: none): no sideways demand until the vehicle is well off the "
                         "ground (ArduCopter holds its attitude target while it thinks it is "
                         "landed, then releases it at once)"),
    "vertical_m": _f(0.5, 0.0, 100.0, lo_open=True, unit="m"),
    "mass_ramp_s": _f(4.0, 0.0, 600.0, unit="s",
                      doc="a vehicle still on the ground when the takeoff reference is "
                          "well above it: the mass estimate ramps up, sweeping the mission's "
                          "mass range in this long, and takes the thrust it lifted off at "
                          "(0: none; docs/takeoff.md)"),
}

LANDING_SCHEMA: Schema = {
    "duration_s": _f(6.0, 0.0, 600.0, lo_open=True, unit="s",
                     doc="C4 transition from the trajectory's end to the hand-over point"),
    "descend_to_m": _f(0.3, 0.0, 100.0, lo_open=True, unit="m",
                       doc="height above the start ground point where the autopilot's land "
                           "mode takes over"),
    "autopilot_land": Spec("bool", True,
                           doc="true: hand over to the autopilot's land mode at descend_to_m; "
                               "false: the app flies down to the ground itself and disarms"),
}

GEOFENCE_SCHEMA: Schema = {
    "kind": _choice("none", "none", "box", "cylinder"),
    "min_ned_m": Spec("vec3", None, -1e5, 1e5, nullable=True, unit="m", doc="box corner (NED)"),
    "max_ned_m": Spec("vec3", None, -1e5, 1e5, nullable=True, unit="m", doc="box corner (NED)"),
    "center_ne_m": Spec("vec2", (0.0, 0.0), -1e5, 1e5, unit="m",
                        doc="cylinder axis (north, east) in the local NED frame"),
    "radius_m": _f(None, 0.0, 1e5, lo_open=True, unit="m", nullable=True, doc="cylinder radius"),
    "min_z_m": _f(None, -1e5, 1e5, unit="m", nullable=True, doc="cylinder top, NED z (up < 0)"),
    "max_z_m": _f(None, -1e5, 1e5, unit="m", nullable=True, doc="cylinder bottom, NED z"),
}

SAFETY_SCHEMA: Schema = {
    "state_timeout_s": _f(0.5, 0.0, 10.0, lo_open=True, unit="s",
                          doc="no fresh vehicle state for this long in flight: safety action"),
    "max_tilt_deg": _f(60.0, 0.0, 180.0, lo_open=True, unit="deg"),
    "max_speed_m_s": _f(10.0, 0.0, 1000.0, lo_open=True, unit="m/s"),
    "max_rate_rad_s": _f(10.0, 0.0, 1000.0, lo_open=True, unit="rad/s"),
    "geofence": GEOFENCE_SCHEMA,
    "action": _choice("land", "hold", "land", "stop"),
    "allow_kill": Spec("bool", False, doc="allow action: stop (disarm in the air)"),
    "reenter_offboard": Spec("bool", False,
                             doc="re-enter offboard when the autopilot leaves it on its own"),
}

VERDICT_SCHEMA: Schema = {
    "max_ss_err_m": _f(0.1, 0.0, 100.0, lo_open=True, unit="m",
                       doc="tracking error at the end of tracking (mean of its last 2 s) "
                           "above this: not flown"),
    "max_pinned_share": _f(0.5, 0.0, 1.0, unit="",
                           doc="share of tracking with m_hat at a projection bound above this"),
    "max_clip_share": _f(0.05, 0.0, 1.0, unit="",
                         doc="share of tracking with the rate command at its clip above this"),
    "min_height_ratio": _f(0.5, 0.0, 1.0, unit="",
                           doc="mean height over the reference's below this: never took off"),
}

MISSION_SCHEMA: Schema = {
    "name": Spec("str", "mission"),
    "description": Spec("str", "", nullable=True),
    "duration_s": _f(60.0, 0.0, 86400.0, lo_open=True, unit="s"),
    "controller": CONTROLLER_SCHEMA,
    "vehicle": VEHICLE_SCHEMA,
    "trajectory": Spec("any", REQUIRED),
    "link": LINK_SCHEMA,
    "autopilot": _choice("auto", "auto", "px4", "ardupilot"),
    "takeoff": TAKEOFF_SCHEMA,
    "landing": LANDING_SCHEMA,
    "prime_s": _f(1.5, 1.0, 60.0, unit="s",
                  doc="how long setpoints stream before the switch to the offboard mode"),
    "safety": SAFETY_SCHEMA,
    "verdict": VERDICT_SCHEMA,
}


@dataclass(frozen=True)
class LinkConfig:
    """``link``: where the autopilot is and who we are on the MAVLink network."""

    url: str = "udpin:127.0.0.1:14540"
    target_sysid: int = 1
    target_compid: int = 1
    compid: int = 191
    sysid: int | None = None
    heartbeat_timeout_s: float = 5.0
    signing_key_file: str | None = None
    quiet_streams: bool = True
    latency_s: float = 0.0
    velocity_bias_tau_s: float | None = None


@dataclass(frozen=True)
class VehicleConfig:
    """``vehicle``: what the companion knows of the vehicle.

    ``thrust_curve`` is the :class:`~offboard.thrustcurve.ThrustCurve` built from
    ``vehicle.thrust_curve`` and ``thrust_max_n``, or None when ``thrust_max_n`` is not
    given; ``thrust_curve_kind`` / ``thrust_curve_quad_a`` are the keys as written.
    """

    m_min_kg: float = 0.1
    m_max_kg: float = 0.3
    m_nominal_kg: float = 0.2  # resolved: null in the file = the middle of the mass range
    bbar_m_s2: float = 1.0
    j_nominal_kg_m2: tuple[float, float, float] = (6.5e-4, 6.5e-4, 1.3e-3)
    thrust_max_n: float | None = None
    torque_max_nm: tuple[float, float, float] | None = None
    thrust_curve: ThrustCurve | None = None
    thrust_curve_kind: str = "linear"
    thrust_curve_quad_a: float = 1.0
    actuator_tau_s: float | None = None
    rate_loop_tau_s: float | None = None
    rate_loop_pid: tuple[float, float, float] | None = None
    drag_max_1_s: float = 1.0
    thrust_calibration: str = "none"  # "none" | "hover" (thrust_max_n from the autopilot)
    hover_mass_kg: float | None = None  # None: m_nominal_kg


@dataclass(frozen=True)
class TakeoffConfig:
    """``takeoff``: hold ``hold_s`` at the start point, then a C4 transition of ``duration_s``."""

    duration_s: float = 6.0
    hold_s: float = 1.0
    vertical_s: float = 0.0
    vertical_m: float = 0.5
    mass_ramp_s: float = 4.0


@dataclass(frozen=True)
class LandingConfig:
    """``landing``: a C4 transition of ``duration_s`` down to ``descend_to_m`` above the start."""

    duration_s: float = 6.0
    descend_to_m: float = 0.3
    autopilot_land: bool = True


@dataclass(frozen=True)
class GeofenceConfig:
    """``safety.geofence``: ``none``, an NED ``box``, or a vertical ``cylinder``."""

    kind: str = "none"
    min_ned_m: tuple[float, float, float] | None = None
    max_ned_m: tuple[float, float, float] | None = None
    center_ne_m: tuple[float, float] = (0.0, 0.0)
    radius_m: float | None = None
    min_z_m: float | None = None
    max_z_m: float | None = None

    def violation(self, pos_ned_m: tuple[float, float, float]) -> str | None:
        """Why ``pos_ned_m`` is outside the fence, or None if inside (or no fence)."""
        x, y, z = pos_ned_m
        if self.kind == "box":
            lo, hi = self.min_ned_m, self.max_ned_m
            assert lo is not None and hi is not None
            for i, ax in enumerate("xyz"):
                if not lo[i] <= pos_ned_m[i] <= hi[i]:
                    return (f"geofence: {ax} = {pos_ned_m[i]:.2f} m outside the box "
                            f"[{lo[i]:g}, {hi[i]:g}] m")
            return None
        if self.kind == "cylinder":
            assert self.radius_m is not None
            r = math.hypot(x - self.center_ne_m[0], y - self.center_ne_m[1])
            if r > self.radius_m:
                return (f"geofence: {r:.2f} m from the cylinder axis, radius "
                        f"{self.radius_m:g} m")
            if self.min_z_m is not None and z < self.min_z_m:
                return f"geofence: z = {z:.2f} m above the cylinder top min_z_m = {self.min_z_m:g}"
            if self.max_z_m is not None and z > self.max_z_m:
                return (f"geofence: z = {z:.2f} m below the cylinder bottom "
                        f"max_z_m = {self.max_z_m:g}")
        return None


@dataclass(frozen=True)
class SafetyConfig:
    """``safety``: limits watched in flight and what to do when one is crossed."""

    state_timeout_s: float = 0.5
    max_tilt_deg: float = 60.0
    max_speed_m_s: float = 10.0
    max_rate_rad_s: float = 10.0
    geofence: GeofenceConfig = field(default_factory=GeofenceConfig)
    action: str = "land"  # "hold" | "land" | "stop"
    allow_kill: bool = False
    reenter_offboard: bool = False


@dataclass(frozen=True)
class Mission:
    """A validated mission: controller, vehicle knowledge, trajectory, and the flight around it.

    ``thrust_max_n`` repeats ``vehicle.thrust_max_n`` (kept for existing callers);
    ``thrust_curve`` is built from ``vehicle.thrust_curve`` when it is given, else None.
    ``link``, ``autopilot``, ``takeoff``, ``landing``, ``prime_s`` and ``safety`` are the
    live-flight sections (see :mod:`offboard.mission`); all have defaults.
    """

    file: str
    name: str
    duration_s: float
    rate_hz: float
    controller: Any  # ControllerParams (imported lazily to keep config import-light)
    trajectory: dict[str, Any]
    thrust_max_n: float | None
    raw: dict[str, Any]
    link: LinkConfig = field(default_factory=LinkConfig)
    autopilot: str = "auto"  # "auto" | "px4" | "ardupilot"
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    thrust_curve: ThrustCurve | None = None  # built when vehicle.thrust_max_n is given
    takeoff: TakeoffConfig = field(default_factory=TakeoffConfig)
    landing: LandingConfig = field(default_factory=LandingConfig)
    prime_s: float = 1.5
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    latency_compensation: str = "off"  # "auto" | "off" | "fixed" (rate output only)
    latency_s: float = 0.0  # the horizon when "fixed"
    verdict: Any = None  # offboard.summary.VerdictLimits (None: its defaults)
    controller_kind: str = "backstepping"  # controller.kind (docs/baselines.md)
    design: Any = None  # offboard.design.gains.Design when controller.gains is auto
    baseline: Any = None  # the Se3Params | CascadeParams of a baseline kind


def _build_mission(d: dict[str, Any], file: str) -> Mission:
    from offboard.control.backstepping import ControllerParams
    from offboard.summary import VerdictLimits

    c, v = d["controller"], d["vehicle"]
    kind = bl.resolve_kind(c, file)
    if c["gains"] == "auto":  # the design sets these (offboard.design.apply)
        from offboard.design.apply import prepare_auto

        c = prepare_auto(c, bl.nominal_mass(v, file), v["m_max_kg"])
    cross_check(file, "vehicle.m_max_kg", v["m_max_kg"], v["m_max_kg"] > v["m_min_kg"],
                f"must be > vehicle.m_min_kg = {v['m_min_kg']:g}")
    m0 = c["initial"]["m_hat_kg"]
    cross_check(file, "controller.initial.m_hat_kg", m0,
                v["m_min_kg"] <= m0 <= v["m_max_kg"],
                f"must lie in [m_min_kg, m_max_kg] = [{v['m_min_kg']:g}, {v['m_max_kg']:g}] kg")
    lim = c["zeta"] * c["sigma_max"]
    cross_check(file, "controller.delta", c["delta"], c["delta"] < lim,
                f"must be < zeta * sigma_max = {lim:g}: the hover equilibrium needs "
                f"sigma(z0) = delta/zeta inside the saturation, so none exists otherwise")
    pr = c["projection"]
    cross_check(file, "controller.projection.eps_delta", pr["eps_delta"],
                pr["eps_delta"] < 1.0 / v["m_max_kg"],
                f"must be < 1/m_max_kg = {1.0 / v['m_max_kg']:g} so that hbar(Delta) stays > 0")
    for i, b in enumerate(c["initial"]["b_hat_m_s2"]):
        cross_check(file, f"controller.initial.b_hat_m_s2[{i}]", b, abs(b) <= v["bbar_m_s2"],
                    f"must lie in [-bbar, bbar] = [-{v['bbar_m_s2']:g}, {v['bbar_m_s2']:g}]")
    jn = v["j_nominal_kg_m2"]
    j0 = c["initial"]["j_hat_kg_m2"] or jn
    for i in range(2):
        ok = pr["j_ratio_min"] * jn[i] <= j0[i] <= pr["j_ratio_max"] * jn[i]
        cross_check(file, f"controller.initial.j_hat_kg_m2[{i}]", j0[i], ok,
                    f"must lie in [j_ratio_min, j_ratio_max] x nominal = "
                    f"[{pr['j_ratio_min'] * jn[i]:g}, {pr['j_ratio_max'] * jn[i]:g}]")
    ad = c["adaptation"]
    params = ControllerParams(
        k1=c["k1"], k2=c["k2"], k3=c["k3"], zeta=c["zeta"],
        gamma1=ad["gamma1"], gamma2=ad["gamma2"], lambda1=ad["lambda1"],
        lambda2=ad["lambda2"], gamma_beta=ad["gamma_beta"],
        sigma_max=c["sigma_max"], delta=c["delta"], g_m_s2=c["g_m_s2"],
        m_min_kg=v["m_min_kg"], m_max_kg=v["m_max_kg"], m_hat0_kg=m0,
        bbar_m_s2=v["bbar_m_s2"], b_hat0_m_s2=c["initial"]["b_hat_m_s2"],
        eps_delta=pr["eps_delta"], eps_b=pr["eps_b"], j_nominal_kg_m2=jn, j_hat0_kg_m2=j0,
        j_ratio_min=pr["j_ratio_min"], j_ratio_max=pr["j_ratio_max"],
        eps_beta_frac=pr["eps_beta_frac"], output=c["output"],
        rate_clip_rad_s=c["rate_output"]["clip_rad_s"], tau_ff_s=c["rate_output"]["tau_ff_s"],
        bias_compensation=c["bias_compensation"], yaw_mode=c["yaw"]["mode"],
        yaw_kp=c["yaw"]["kp"], yaw_kd=c["yaw"]["kd"], adaptive=kind != "nonadaptive",
    )
    traj = validate_trajectory(d["trajectory"], file)
    vehicle, curve = _build_vehicle(v, file)
    design = None
    if c["gains"] == "auto":
        from offboard.design.apply import auto_params

        params, design = auto_params(params, vehicle, d, traj, file)
    return Mission(
        file=file, name=d["name"], duration_s=d["duration_s"], rate_hz=c["rate_hz"],
        controller=params, trajectory=traj, thrust_max_n=v["thrust_max_n"], raw=d,
        link=LinkConfig(**d["link"]), autopilot=d["autopilot"], vehicle=vehicle,
        thrust_curve=curve, takeoff=TakeoffConfig(**d["takeoff"]),
        landing=LandingConfig(**d["landing"]), prime_s=d["prime_s"],
        safety=_build_safety(d["safety"], file),
        latency_compensation=c["rate_output"]["latency_compensation"],
        latency_s=c["rate_output"]["latency_s"],
        verdict=VerdictLimits(**d["verdict"]), controller_kind=kind, design=design,
        baseline=bl.build_baseline(kind, c, vehicle.m_nominal_kg, jn, v["thrust_max_n"]),
    )


def _build_vehicle(v: dict[str, Any], file: str) -> tuple[VehicleConfig, ThrustCurve | None]:
    tc = v["thrust_curve"]
    cross_check(file, "vehicle.thrust_curve.kind", tc["kind"],
                tc["kind"] == "linear" or v["thrust_max_n"] is not None
                or v["thrust_calibration"] == "hover",
                "a quadratic thrust curve needs vehicle.thrust_max_n (the thrust at 1.0)")
    curve = None
    if v["thrust_max_n"] is not None:
        curve = ThrustCurve(v["thrust_max_n"], tc["kind"], tc["quad_a"])
    vehicle = VehicleConfig(
        m_min_kg=v["m_min_kg"], m_max_kg=v["m_max_kg"], bbar_m_s2=v["bbar_m_s2"],
        j_nominal_kg_m2=v["j_nominal_kg_m2"], thrust_max_n=v["thrust_max_n"],
        torque_max_nm=v["torque_max_nm"], thrust_curve=curve, thrust_curve_kind=tc["kind"],
        thrust_curve_quad_a=tc["quad_a"], m_nominal_kg=bl.nominal_mass(v, file),
        actuator_tau_s=v["actuator_tau_s"], rate_loop_tau_s=v["rate_loop_tau_s"],
        rate_loop_pid=v["rate_loop_pid"], drag_max_1_s=v["drag_max_1_s"],
        thrust_calibration=v["thrust_calibration"],
        hover_mass_kg=v["hover_mass_kg"],
    )
    return vehicle, curve


def _build_safety(s: dict[str, Any], file: str) -> SafetyConfig:
    gf = s["geofence"]
    pre = "safety.geofence."
    if gf["kind"] == "box":
        for k in ("min_ned_m", "max_ned_m"):
            cross_check(file, pre + k, gf[k], gf[k] is not None,
                        "is required for geofence kind 'box': a list of 3 numbers (m, NED)")
        for i in range(3):
            lo, hi = gf["min_ned_m"][i], gf["max_ned_m"][i]
            cross_check(file, f"{pre}min_ned_m[{i}]", lo, lo < hi,
                        f"must be < safety.geofence.max_ned_m[{i}] = {hi:g}")
    elif gf["kind"] == "cylinder":
        cross_check(file, pre + "radius_m", gf["radius_m"], gf["radius_m"] is not None,
                    "is required for geofence kind 'cylinder': a number in (0, 100000] m")
        lo, hi = gf["min_z_m"], gf["max_z_m"]
        if lo is not None and hi is not None:
            cross_check(file, pre + "min_z_m", lo, lo < hi,
                        f"must be < safety.geofence.max_z_m = {hi:g} (NED: up is negative)")
    cross_check(file, "safety.action", s["action"], s["action"] != "stop" or s["allow_kill"],
                "'stop' disarms in the air (the vehicle falls): it needs safety.allow_kill: true")
    return SafetyConfig(
        state_timeout_s=s["state_timeout_s"], max_tilt_deg=s["max_tilt_deg"],
        max_speed_m_s=s["max_speed_m_s"], max_rate_rad_s=s["max_rate_rad_s"],
        geofence=GeofenceConfig(**gf), action=s["action"], allow_kill=s["allow_kill"],
        reenter_offboard=s["reenter_offboard"],
    )


def load_mission(path: str | Path) -> Mission:
    """Load and validate a mission YAML."""
    return load(path, MISSION_SCHEMA, _build_mission)
