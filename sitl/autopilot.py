"""The emulated flight controller: modes, arming, offboard semantics, inner loops.

Pure: no sockets, no clock. The server calls the ``handle_*`` methods with the
sim time of arrival and ``step(dt)`` once per physics step. What it emulates,
dialect by dialect (PX4 and ArduCopter):

* **PX4.** OFFBOARD (main mode 6) is refused unless setpoints have streamed
  at more than 2 Hz for at least 1 s. In OFFBOARD a setpoint stream lost for
  ``COM_OF_LOSS_T`` (default 1 s) triggers the failsafe: hold (AUTO.LOITER)
  for ``SIM_FS_HOLD_T`` s, then AUTO.LAND. SET_ATTITUDE_TARGET takes the rate
  path only when the attitude is ignored (bit 7) and the roll and pitch rates
  are present; otherwise the attitude path (quaternion + thrust) when the
  attitude is present. ``thrust`` is normalized 0..1 through the plant's
  thrust curve.
* **ArduCopter.** GUIDED (4) and GUIDED_NOGPS (20) take SET_ATTITUDE_TARGET;
  body rates are used only when all three are present (all-or-none), else the
  quaternion. ``thrust`` is a climb-rate demand (0.5 = hold altitude) unless
  GUID_OPTIONS bit 3 (value 8) makes it thrust. With no target for
  GUID_TIMEOUT (3 s) the vehicle levels, stops turning (keeps its heading) and
  holds its altitude (zero climb rate).
* **The actuator path.** SET_ACTUATOR_CONTROL_TARGET group 0 (normalized
  roll, pitch, yaw torque in -1..1 and thrust in 0..1) drives the plant's
  torques directly, scaled by the configured maxima. Real PX4 dropped this
  message in 1.14; this SITL keeps it for both dialects (in their offboard
  modes) so the paper's torque output can be flown over MAVLink.

Inner loops, all at the physics rate: a PX4-like rate PID
(:mod:`sitl.rate_loop`, integrator reset while disarmed or landed, non-finite
output replaced by zero), a quaternion attitude P loop, and a position /
velocity loop for the hold and land modes that work without a companion. Land
descends at the land speed and disarms after ``COM_DISARM_LAND`` s on the
ground.

Every MAVLink number and mode here is :mod:`offboard.link.protocol`'s; the PX4
modes emulated are a named selection of its table (:data:`EMULATED_PX4_MAIN`).
One file: modes, failsafes, parameters and inner loops share the emulated flight
controller's state and are cohesive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from offboard.geometry import quat_to_rot, rot_to_quat, yaw_of
from offboard.link import protocol
from offboard.link.protocol import (
    COPTER_LAND_LIKE,
    COPTER_MODES,
    COPTER_OFFBOARD_LIKE,
    COPTER_STABILIZE,
    GUID_OPTIONS,
    GUID_OPTIONS_THRUST_AS_THRUST,
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_SEVERITY_ERROR,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    PX4_AUTO_READY,
    PX4_AUTO_RTL,
    PX4_AUTO_TAKEOFF,
    PX4_HOLD,
    PX4_LAND,
    PX4_LAND_LIKE,
    PX4_MAIN_ACRO,
    PX4_MAIN_ALTCTL,
    PX4_MAIN_AUTO,
    PX4_MAIN_MANUAL,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
    PX4_MAIN_STABILIZED,
    PX4_OFFBOARD,
    PX4_POSCTL,
    TM_ATTITUDE_IGNORE,
    TM_PITCH_RATE_IGNORE,
    TM_ROLL_RATE_IGNORE,
    TM_THROTTLE_IGNORE,
    TM_YAW_RATE_IGNORE,
)
from offboard.thrustcurve import ThrustCurve
from offboard.types import Vec3
from sitl.dynamics import OMEGA, POS, PZ, R22, ROT, VEL, VZ, Plant
from sitl.rate_loop import RateLoop, RateLoopParams

# The PX4 modes this SITL emulates, a selection from the protocol table
# (protocol.PX4_MAIN_MODES / PX4_AUTO_SUB_MODES): every main mode up to STABILIZED and
# the AUTO sub modes up to LAND. RATTITUDE, SIMPLE, TERMINATION and the AUTO sub modes
# FOLLOW_TARGET, PRECLAND and VTOL_TAKEOFF are refused (MAV_RESULT_DENIED) as unknown.
EMULATED_PX4_MAIN = frozenset({PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL,
                               PX4_MAIN_AUTO, PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD,
                               PX4_MAIN_STABILIZED})
EMULATED_PX4_AUTO_SUB = frozenset({PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER,
                                   PX4_AUTO_MISSION, PX4_AUTO_RTL, PX4_AUTO_LAND})
# ArduCopter: every mode of protocol.COPTER_MODES is accepted.

# PX4's offboard availability: a setpoint stream faster than 2 Hz (no gap over 0.5 s)
# for at least 1 s; a gap over 0.5 s starts a new stream.
OFFBOARD_STREAM_GAP_S = 0.5
OFFBOARD_STREAM_MIN_S = 1.0
# SET_ATTITUDE_TARGET's attitude path refuses a quaternion of squared norm below this.
MIN_Q_NORM2 = 1e-6
# Auto-disarm delay when neither COM_DISARM_LAND nor DISARM_DELAY is a parameter.
DEFAULT_DISARM_DELAY_S = 2.0
# On the ground, hold needs no thrust unless its target is more than this above.
HOLD_GROUND_MARGIN_M = 0.05
# Attitude loop: body-rate setpoints are clipped to +-MAX_RATE_SP_RAD_S.
MAX_RATE_SP_RAD_S = 6.0
# Hold / land: the vertical demand keeps at least this fraction of gravity (never a dive),
# and the climb-rate path divides by a cosine of the tilt (R22) of at least MIN_COS_TILT.
MIN_VERTICAL_G_FRACTION = 0.2
MIN_COS_TILT = 0.3
# ArduCopter's climb-rate reading of SET_ATTITUDE_TARGET.thrust: this value holds altitude.
CLIMB_HOLD_THRUST = 0.5
# STATUSTEXT.text holds at most 50 characters.
STATUSTEXT_LEN = 50


@dataclass(frozen=True)
class Param:
    """One autopilot parameter with its schema (PX4's way: default, range, unit, text)."""

    name: str
    default: float
    lo: float
    hi: float
    unit: str = ""
    doc: str = ""
    is_int: bool = False


def param_table(dialect: str, rl: RateLoopParams) -> list[Param]:
    """The parameters this SITL serves over the parameter protocol."""
    if dialect == "px4":
        return [
            Param("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "offboard setpoint loss timeout"),
            Param("SIM_FS_HOLD_T", 3.0, 0.0, 600.0, "s", "failsafe hold time before land"),
            Param("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "auto-disarm delay after landing"),
            Param("MPC_LAND_SPEED", 0.7, 0.1, 5.0, "m/s", "land descent speed"),
            Param("MPC_XY_P", 0.95, 0.0, 5.0, "1/s", "position gain"),
            Param("MPC_XY_VEL_P", 3.0, 0.0, 20.0, "1/s", "velocity gain"),
            Param("MPC_Z_P", 1.0, 0.0, 5.0, "1/s", "altitude gain"),
            Param("MPC_Z_VEL_P", 4.0, 0.0, 20.0, "1/s", "vertical velocity gain"),
            Param("MPC_Z_VEL_I", 2.0, 0.0, 20.0, "1/s^2", "vertical velocity integral gain"),
            Param("MPC_TILTMAX_AIR", 35.0, 5.0, 89.0, "deg", "maximum tilt in auto modes"),
            Param("MC_ROLL_P", 6.5, 0.0, 30.0, "1/s", "roll attitude gain"),
            Param("MC_PITCH_P", 6.5, 0.0, 30.0, "1/s", "pitch attitude gain"),
            Param("MC_YAW_P", 2.8, 0.0, 30.0, "1/s", "yaw attitude gain"),
            *_rate_params("px4", 0, rl), *_rate_params("px4", 1, rl), *_rate_params("px4", 2, rl),
        ]
    return [
        Param(GUID_OPTIONS, 0.0, 0.0, 65535.0, "", "bit 3 (8): thrust as thrust", True),
        Param("GUID_TIMEOUT", 3.0, 0.1, 5.0, "s", "guided attitude target timeout"),
        Param("DISARM_DELAY", 2.0, 0.0, 127.0, "s", "auto-disarm delay after landing", True),
        Param("LAND_SPEED", 50.0, 30.0, 200.0, "cm/s", "land descent speed"),
        Param("PILOT_SPEED_UP", 250.0, 50.0, 500.0, "cm/s", "climb rate at thrust 1"),
        Param("PILOT_SPEED_DN", 150.0, 50.0, 500.0, "cm/s", "descent rate at thrust 0"),
        Param("PSC_POSXY_P", 1.0, 0.0, 5.0, "1/s", "position gain"),
        Param("PSC_VELXY_P", 3.0, 0.0, 20.0, "1/s", "velocity gain"),
        Param("PSC_POSZ_P", 1.0, 0.0, 5.0, "1/s", "altitude gain"),
        Param("PSC_VELZ_P", 4.0, 0.0, 20.0, "1/s", "vertical velocity gain"),
        Param("PSC_VELZ_I", 2.0, 0.0, 20.0, "1/s^2", "vertical velocity integral gain"),
        Param("ANGLE_MAX", 3500.0, 1000.0, 8000.0, "cdeg", "maximum lean angle"),
        Param("ATC_ANG_RLL_P", 6.5, 0.0, 30.0, "1/s", "roll attitude gain"),
        Param("ATC_ANG_PIT_P", 6.5, 0.0, 30.0, "1/s", "pitch attitude gain"),
        Param("ATC_ANG_YAW_P", 2.8, 0.0, 30.0, "1/s", "yaw attitude gain"),
        *_rate_params("ardupilot", 0, rl), *_rate_params("ardupilot", 1, rl),
        *_rate_params("ardupilot", 2, rl),
    ]


# Rate-loop parameter names per axis: P, I, D, FF, integrator limit. MAVLink param ids
# are at most 16 characters, so PX4 names its integrator limits MC_RR_INT_LIM etc.
RATE_PARAM_NAMES: dict[str, tuple[tuple[str, str, str, str, str], ...]] = {
    "px4": tuple((f"MC_{ax}RATE_P", f"MC_{ax}RATE_I", f"MC_{ax}RATE_D", f"MC_{ax}RATE_FF",
                  f"MC_{a}R_INT_LIM") for ax, a in (("ROLL", "R"), ("PITCH", "P"),
                                                    ("YAW", "Y"))),
    "ardupilot": tuple((f"ATC_RAT_{ax}_P", f"ATC_RAT_{ax}_I", f"ATC_RAT_{ax}_D",
                        f"ATC_RAT_{ax}_FF", f"ATC_RAT_{ax}_IMAX") for ax in ("RLL", "PIT", "YAW")),
}


def _rate_params(dialect: str, i: int, rl: RateLoopParams) -> list[Param]:
    names = RATE_PARAM_NAMES[dialect][i]
    vals = (rl.kp[i], rl.ki[i], rl.kd[i], rl.ff[i], rl.int_lim[i])
    his = (1e4, 1e5, 1e3, 1e3, 1e5)
    docs = ("rate P (1/s, times J)", "rate I (1/s^2)", "rate D", "rate feed-forward",
            "rate integrator limit (rad/s^2)")
    return [Param(n, v, 0.0, h, "", d) for n, v, h, d in zip(names, vals, his, docs)]


@dataclass(frozen=True)
class AutopilotConfig:
    """Static autopilot settings (the tunable ones are parameters)."""

    dialect: str = "px4"  # "px4" | "ardupilot"
    version: tuple[int, int, int] = (1, 13, 3)
    thrust_curve: ThrustCurve = field(default_factory=lambda: ThrustCurve(8.0))
    torque_max_nm: Vec3 = (0.05, 0.05, 0.02)
    hover_mass_kg: float = 0.2  # the autopilot's belief, for hold / land modes
    rate_loop: RateLoopParams = field(default_factory=RateLoopParams)
    param_overrides: tuple[tuple[str, float], ...] = ()


@dataclass
class Setpoint:
    """The last offboard setpoint, as decoded."""

    kind: str  # "rates" | "attitude" | "actuator" | "climb_rates" | "climb_attitude"
    t_s: float
    rates: Vec3 = (0.0, 0.0, 0.0)
    q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    thrust_n: float = 0.0
    climb_rate_m_s: float = 0.0
    torque_nm: Vec3 = (0.0, 0.0, 0.0)
    yaw_rate: float | None = None


@dataclass
class Autopilot:
    """An emulated PX4 / ArduCopter around a :class:`sitl.dynamics.Plant`."""

    plant: Plant
    cfg: AutopilotConfig
    armed: bool = False
    mode: tuple[int, int] = PX4_POSCTL
    params: dict[str, float] = field(default_factory=dict)
    setpoint: Setpoint | None = None
    failsafe: str | None = None
    messages: list[tuple[int, str]] = field(default_factory=list)  # (severity, text) to send
    counters: dict[str, int] = field(default_factory=dict)
    _schema: dict[str, Param] = field(default_factory=dict)
    _rate_names: frozenset[str] = frozenset()
    _rate: RateLoop = field(init=False)
    _sp_first_t: float = -1e9
    _sp_last_t: float = -1e9
    _hold_pos: Vec3 | None = None
    _hold_yaw: float = 0.0
    _fs_t: float = 0.0
    _ground_t: float | None = None
    _vz_int: float = 0.0
    _ctl: tuple[float, Vec3] = (0.0, (0.0, 0.0, 0.0))
    _last_rate_sp: Vec3 = (0.0, 0.0, 0.0)
    _last_q_sp: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        d = self.cfg.dialect
        if d not in ("px4", "ardupilot"):
            raise ValueError(f"dialect must be px4 or ardupilot, got {d!r}")
        self._schema = {p.name: p for p in param_table(d, self.cfg.rate_loop)}
        self._rate_names = frozenset(n for axis in RATE_PARAM_NAMES[d] for n in axis)
        self.params = {p.name: p.default for p in self._schema.values()}
        for name, value in self.cfg.param_overrides:
            if name not in self.params:
                raise ValueError(f"unknown autopilot parameter {name!r}")
            self.params[name] = float(value)
        self._rate = RateLoop(self._rate_params())
        self.mode = PX4_POSCTL if d == "px4" else (COPTER_STABILIZE, 0)
        self.counters = {"setpoints": 0, "setpoints_rejected": 0, "commands": 0}

    # ------------------------------------------------------------------ identity
    @property
    def autopilot_id(self) -> int:
        """MAV_AUTOPILOT of the dialect."""
        return protocol.autopilot_id(self.cfg.dialect)

    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode of the mode (:func:`offboard.link.protocol.pack_mode`)."""
        return protocol.pack_mode(self.cfg.dialect, self.mode)

    def base_mode(self) -> int:
        """HEARTBEAT.base_mode: CUSTOM_MODE_ENABLED, plus SAFETY_ARMED while armed and
        GUIDED_ENABLED in the offboard mode."""
        b = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            b |= MAV_MODE_FLAG_SAFETY_ARMED
        if self._category() == "offboard":
            b |= MAV_MODE_FLAG_GUIDED_ENABLED
        return b

    def system_status(self) -> int:
        """MAV_STATE: CRITICAL during a failsafe, ACTIVE armed, STANDBY otherwise."""
        if self.failsafe is not None and self.armed:
            return MAV_STATE_CRITICAL
        return MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY

    def mode_name(self) -> str:
        """Human name of the current mode (:func:`offboard.link.protocol.mode_name`)."""
        return protocol.mode_name(self.cfg.dialect, self.custom_mode())

    def landed_state(self) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        if self.plant.on_ground:
            return MAV_LANDED_STATE_ON_GROUND
        if self._category() == "land":
            return MAV_LANDED_STATE_LANDING
        return MAV_LANDED_STATE_IN_AIR

    def version_int(self) -> int:
        """AUTOPILOT_VERSION.flight_sw_version (:func:`offboard.link.protocol.version_int`)."""
        return protocol.version_int(*self.cfg.version)

    # ------------------------------------------------------------------ params
    def param_list(self) -> list[tuple[str, float, bool]]:
        """(name, value, is_int) in a stable order."""
        return [(n, self.params[n], self._schema[n].is_int) for n in self._schema]

    def param_set(self, name: str, value: float) -> bool:
        """Set a parameter if known and in range; returns whether it changed."""
        p = self._schema.get(name)
        if p is None or not math.isfinite(value) or not p.lo <= value <= p.hi:
            return False
        self.params[name] = float(int(value)) if p.is_int else float(value)
        if name in self._rate_names:
            self._rate.params = self._rate_params()
        return True

    def _rate_params(self) -> RateLoopParams:
        g = self.params.get
        axes = RATE_PARAM_NAMES[self.cfg.dialect]

        def v(k: int) -> Vec3:
            return (g(axes[0][k], 0.0), g(axes[1][k], 0.0), g(axes[2][k], 0.0))  # type: ignore

        return RateLoopParams(kp=v(0), ki=v(1), kd=v(2), ff=v(3), int_lim=v(4),
                              j_ap_kg_m2=self.cfg.rate_loop.j_ap_kg_m2)

    # ------------------------------------------------------------------ modes
    def _category(self, mode: tuple[int, int] | None = None) -> str:
        m = self.mode if mode is None else mode
        if self.cfg.dialect == "px4":
            if m == PX4_OFFBOARD:
                return "offboard"
            if m in PX4_LAND_LIKE:
                return "land"
            return "hold"
        if m[0] in COPTER_OFFBOARD_LIKE:
            return "offboard"
        if m[0] in COPTER_LAND_LIKE:
            return "land"
        return "hold"

    def offboard_signal_ok(self, t: float) -> bool:
        """PX4's offboard availability: > 2 Hz stream for at least 1 s."""
        return (t - self._sp_last_t <= OFFBOARD_STREAM_GAP_S
                and self._sp_last_t - self._sp_first_t >= OFFBOARD_STREAM_MIN_S)

    def set_mode(self, t: float, mode: tuple[int, int], reason: str = "") -> int:
        """Switch mode; returns a MAV_RESULT."""
        d = self.cfg.dialect
        if d == "px4":
            main, sub = mode
            if main not in EMULATED_PX4_MAIN or (
                    main == PX4_MAIN_AUTO and sub not in EMULATED_PX4_AUTO_SUB):
                return MAV_RESULT_DENIED
            if main != PX4_MAIN_AUTO:
                mode = (main, 0)
            if mode == PX4_OFFBOARD and not self.offboard_signal_ok(t):
                self._say(MAV_SEVERITY_WARNING,
                          "Switching to Offboard is currently not available: no setpoints")
                return MAV_RESULT_TEMPORARILY_REJECTED
        elif mode[0] not in COPTER_MODES:
            return MAV_RESULT_FAILED
        else:
            mode = (mode[0], 0)
        if mode != self.mode:
            self._enter(t, mode, reason)
        return MAV_RESULT_ACCEPTED

    def _enter(self, t: float, mode: tuple[int, int], reason: str = "") -> None:
        self.mode = mode
        if self._category(mode) != "offboard":
            s = self.plant.s
            self._hold_pos = s[POS]
            self._hold_yaw = yaw_of(s[ROT])
            self._vz_int = 0.0
        if self._category(mode) != "land":
            self._ground_t = None
        if reason != "failsafe":
            self.failsafe = None
        self._say(MAV_SEVERITY_INFO,
                  f"mode {self.mode_name()}" + (f" ({reason})" if reason else ""))

    def _say(self, severity: int, text: str) -> None:
        self.messages.append((severity, text[:STATUSTEXT_LEN]))

    # ------------------------------------------------------------------ commands
    def arm(self, t: float, arm: bool, force: bool) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM."""
        if arm:
            if self.armed:
                return MAV_RESULT_ACCEPTED
            if self._category() == "offboard" and self.cfg.dialect == "px4" and not (
                    self.offboard_signal_ok(t) or force):
                return MAV_RESULT_DENIED
            if not self.plant.on_ground and not force and self.plant.params.ground:
                return MAV_RESULT_DENIED
            self.armed = True
            self._rate.reset()
            self._vz_int = 0.0
            self._ground_t = None
            self._say(MAV_SEVERITY_INFO, "Armed")
            return MAV_RESULT_ACCEPTED
        if not self.armed:
            return MAV_RESULT_ACCEPTED
        if not self.plant.on_ground and self.plant.params.ground and not force:
            self._say(MAV_SEVERITY_WARNING, "Disarming denied: not landed")
            return MAV_RESULT_DENIED
        self._disarm("commanded" if not force else "forced")
        return MAV_RESULT_ACCEPTED

    def _disarm(self, why: str) -> None:
        self.armed = False
        self._rate.reset()
        self.failsafe = None
        self._say(MAV_SEVERITY_INFO, f"Disarmed ({why})")

    def land(self, t: float) -> int:
        """MAV_CMD_NAV_LAND: the dialect's land mode."""
        return self.set_mode(t, protocol.land_mode_of(self.cfg.dialect)[1], "land")

    # ------------------------------------------------------------------ setpoints
    def handle_attitude_target(self, t: float, type_mask: int, q: tuple[float, ...],
                               rates: Vec3, thrust: float) -> bool:
        """SET_ATTITUDE_TARGET; returns False (and counts it) when the message is unusable."""
        vals = (*q, *rates, thrust)
        if not all(math.isfinite(x) for x in vals):
            self.counters["setpoints_rejected"] += 1
            return False
        if type_mask & TM_THROTTLE_IGNORE:
            self.counters["setpoints_rejected"] += 1
            return False
        att_ignored = bool(type_mask & TM_ATTITUDE_IGNORE)
        rp_present = not (type_mask & (TM_ROLL_RATE_IGNORE | TM_PITCH_RATE_IGNORE))
        yaw_present = not (type_mask & TM_YAW_RATE_IGNORE)
        if self.cfg.dialect == "px4":
            if att_ignored and rp_present:
                kind = "rates"
            elif not att_ignored:
                kind = "attitude"
            else:
                self.counters["setpoints_rejected"] += 1
                return False
            sp = Setpoint(kind, t, rates=(rates[0], rates[1], rates[2] if yaw_present else 0.0),
                          q=tuple(q), thrust_n=self.cfg.thrust_curve.to_newtons(thrust),  # type: ignore
                          yaw_rate=rates[2] if yaw_present else None)
        else:
            all_rates = rp_present and yaw_present
            if all_rates:
                kind = "rates"
            elif not att_ignored:
                kind = "attitude"
            else:
                self.counters["setpoints_rejected"] += 1
                return False
            as_thrust = int(self.params[GUID_OPTIONS]) & GUID_OPTIONS_THRUST_AS_THRUST
            sp = Setpoint(kind if as_thrust else "climb_" + kind, t, rates=tuple(rates),  # type: ignore
                          q=tuple(q), thrust_n=self.cfg.thrust_curve.to_newtons(thrust),  # type: ignore
                          climb_rate_m_s=self._climb_rate(thrust))
        if kind == "attitude" and sum(c * c for c in q) < MIN_Q_NORM2:
            self.counters["setpoints_rejected"] += 1
            return False
        self._accept(t, sp)
        return True

    def _climb_rate(self, thrust: float) -> float:
        up = self.params["PILOT_SPEED_UP"] / 100.0
        dn = self.params["PILOT_SPEED_DN"] / 100.0
        x = min(max(thrust, 0.0), 1.0)
        h = CLIMB_HOLD_THRUST
        return (x - h) * 2.0 * (up if x >= h else dn)  # positive = climb

    def handle_actuator_target(self, t: float, group: int, controls: tuple[float, ...]) -> bool:
        """SET_ACTUATOR_CONTROL_TARGET group 0: normalized torques and thrust."""
        if group != 0 or not all(math.isfinite(c) for c in controls[:4]):
            self.counters["setpoints_rejected"] += 1
            return False
        tm = self.cfg.torque_max_nm
        tq = tuple(max(-1.0, min(1.0, controls[i])) * tm[i] for i in range(3))
        sp = Setpoint("actuator", t, thrust_n=self.cfg.thrust_curve.to_newtons(controls[3]),
                      torque_nm=tq)  # type: ignore[arg-type]
        self._accept(t, sp)
        return True

    def _accept(self, t: float, sp: Setpoint) -> None:
        if t - self._sp_last_t > OFFBOARD_STREAM_GAP_S:
            self._sp_first_t = t
        self._sp_last_t = t
        self.setpoint = sp
        self.counters["setpoints"] += 1

    # ------------------------------------------------------------------ stepping
    def step(self, t: float, dt: float) -> None:
        """One physics step at sim time ``t``: failsafes, the mode's control, the plant."""
        self._failsafes(t)
        thrust, torque = self._control(t, dt)
        self._ctl = (thrust, torque)
        self.plant.step(thrust, torque, dt)
        self._auto_disarm(t + dt)

    def _failsafes(self, t: float) -> None:
        cat = self._category()
        if self.cfg.dialect == "px4":
            if cat == "offboard" and self.armed and (
                    t - self._sp_last_t > self.params["COM_OF_LOSS_T"]):
                self.failsafe = "offboard lost"
                self._fs_t = t
                self._say(MAV_SEVERITY_ERROR, "Failsafe: offboard lost, hold then land")
                self._enter(t, PX4_HOLD, "failsafe")
            elif (self.failsafe == "offboard lost" and self.mode == PX4_HOLD
                  and t - self._fs_t >= self.params["SIM_FS_HOLD_T"]):
                self._enter(t, PX4_LAND, "failsafe")

    def _auto_disarm(self, t: float) -> None:
        if not self.armed or not self.plant.on_ground or self._category() != "land":
            self._ground_t = None
            return
        if self._ground_t is None:
            self._ground_t = t
        delay = self.params.get("COM_DISARM_LAND",
                                self.params.get("DISARM_DELAY", DEFAULT_DISARM_DELAY_S))
        if delay >= 0 and t - self._ground_t >= delay:
            self._disarm("landed")

    def _control(self, t: float, dt: float) -> tuple[float, Vec3]:
        s = self.plant.s
        omega = s[OMEGA]
        if not self.armed:
            self._rate.update(omega, (0.0, 0.0, 0.0), dt, active=False)
            return 0.0, (0.0, 0.0, 0.0)
        cat = self._category()
        sp = self.setpoint
        if cat == "offboard":
            if sp is None:
                return self._hold_control(dt, climb=None)
            if self.cfg.dialect == "ardupilot" and t - sp.t_s > self.params["GUID_TIMEOUT"]:
                # GUID_TIMEOUT, as ArduCopter: level, zero yaw rate (the heading stays where
                # it is), zero climb rate
                level = _attitude_from_z(0.0, 0.0, 1.0, yaw_of(s[ROT]))
                return self._attitude_control(dt, level, None, self._vertical_thrust(dt, 0.0))
            if sp.kind == "actuator":
                self._rate.update(omega, omega, dt, active=False)
                return sp.thrust_n, sp.torque_nm
            if sp.kind in ("rates", "climb_rates"):
                thrust = sp.thrust_n if sp.kind == "rates" else self._vertical_thrust(
                    dt, sp.climb_rate_m_s)
                return thrust, self._rates_to_torque(omega, sp.rates, dt)
            thrust = sp.thrust_n if sp.kind == "attitude" else self._vertical_thrust(
                dt, sp.climb_rate_m_s)
            return self._attitude_control(dt, sp.q, sp.yaw_rate, thrust)
        if cat == "land":
            speed = (self.params["MPC_LAND_SPEED"] if self.cfg.dialect == "px4"
                     else self.params["LAND_SPEED"] / 100.0)
            return self._hold_control(dt, climb=-speed)
        return self._hold_control(dt, climb=None)

    def _rates_to_torque(self, omega: Vec3, rate_sp: Vec3, dt: float) -> Vec3:
        self._last_rate_sp = rate_sp
        return self._rate.update(omega, rate_sp, dt, active=not self.plant.on_ground)

    def _gains(self) -> dict[str, float]:
        p = self.params
        if self.cfg.dialect == "px4":
            return {"xy_p": p["MPC_XY_P"], "xy_v": p["MPC_XY_VEL_P"], "z_p": p["MPC_Z_P"],
                    "z_v": p["MPC_Z_VEL_P"], "z_i": p["MPC_Z_VEL_I"],
                    "tilt": math.radians(p["MPC_TILTMAX_AIR"]),
                    "att": (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"])}
        return {"xy_p": p["PSC_POSXY_P"], "xy_v": p["PSC_VELXY_P"], "z_p": p["PSC_POSZ_P"],
                "z_v": p["PSC_VELZ_P"], "z_i": p["PSC_VELZ_I"],
                "tilt": math.radians(p["ANGLE_MAX"] / 100.0),
                "att": (p["ATC_ANG_RLL_P"], p["ATC_ANG_PIT_P"], p["ATC_ANG_YAW_P"])}

    def _vertical_thrust(self, dt: float, climb_m_s: float) -> float:
        """Thrust (N) for a climb-rate demand (positive up), level flight assumed."""
        g = self._gains()
        vz = self.plant.s[VZ]
        e = (-climb_m_s) - vz  # NED: climb is negative vz
        self._vz_int += g["z_i"] * e * dt
        acc = g["z_v"] * e + self._vz_int  # NED downward acceleration demand
        m = self.cfg.hover_mass_kg
        r22 = max(self.plant.s[R22], MIN_COS_TILT)
        return max(0.0, m * (self.plant.params.g_m_s2 - acc) / r22)

    def _hold_control(self, dt: float, climb: float | None) -> tuple[float, Vec3]:
        """Position hold (climb None) or descent at ``-climb`` with horizontal hold."""
        s = self.plant.s
        if self._hold_pos is None:
            self._hold_pos = s[POS]
            self._hold_yaw = yaw_of(s[ROT])
        if self.plant.on_ground and (
                climb is not None or self._hold_pos[2] >= s[PZ] - HOLD_GROUND_MARGIN_M):
            self._rate.update(s[OMEGA], (0.0, 0.0, 0.0), dt, active=False)
            self._vz_int = 0.0
            return 0.0, (0.0, 0.0, 0.0)
        g = self._gains()
        hx, hy, hz = self._hold_pos
        px, py, pz = s[POS]
        vx, vy, vz = s[VEL]
        vsx = g["xy_p"] * (hx - px)
        vsy = g["xy_p"] * (hy - py)
        vsz = g["z_p"] * (hz - pz) if climb is None else -climb
        ax = g["xy_v"] * (vsx - vx)
        ay = g["xy_v"] * (vsy - vy)
        ez = vsz - vz
        self._vz_int += g["z_i"] * ez * dt
        az = g["z_v"] * ez + self._vz_int
        gz = self.plant.params.g_m_s2
        # T R u3 = m (g u3 - a): body z (down) along (-ax, -ay, g - az)
        fx, fy, fz = -ax, -ay, max(gz - az, MIN_VERTICAL_G_FRACTION * gz)
        horiz = math.hypot(fx, fy)
        tmax = math.tan(g["tilt"])
        if horiz > tmax * fz:
            k = tmax * fz / horiz
            fx, fy = fx * k, fy * k
        n = math.sqrt(fx * fx + fy * fy + fz * fz)
        thrust = self.cfg.hover_mass_kg * n
        q_sp = _attitude_from_z(fx / n, fy / n, fz / n, self._hold_yaw)
        return self._attitude_control(dt, q_sp, None, thrust)

    def _attitude_control(self, dt: float, q_sp: tuple[float, ...], yaw_rate: float | None,
                          thrust: float) -> tuple[float, Vec3]:
        s = self.plant.s
        q = rot_to_quat(s[ROT])  # type: ignore[arg-type]
        self._last_q_sp = tuple(q_sp)  # type: ignore[assignment]
        # error quaternion q_e = q^-1 * q_sp
        w1, x1, y1, z1 = q[0], -q[1], -q[2], -q[3]
        w2, x2, y2, z2 = _normalize_q(q_sp)
        ew = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
        ex = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
        ey = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
        ez = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
        sgn = 2.0 if ew >= 0.0 else -2.0
        kr, kp, ky = self._gains()["att"]
        rate_sp = (sgn * kr * ex, sgn * kp * ey, sgn * ky * ez + (yaw_rate or 0.0))
        lim = MAX_RATE_SP_RAD_S
        rate_sp = tuple(max(-lim, min(lim, r)) for r in rate_sp)  # type: ignore[assignment]
        return thrust, self._rates_to_torque(s[OMEGA], rate_sp, dt)  # type: ignore

    def attitude_target(self) -> tuple[tuple[float, ...], Vec3, float]:
        """The setpoint in use now, for ATTITUDE_TARGET: (q, body rates, thrust N)."""
        return self._last_q_sp, self._last_rate_sp, self._ctl[0]

    def actuator_output(self) -> tuple[float, Vec3]:
        """Thrust (N) and torque (N m) commanded to the motors in the last step."""
        return self._ctl


def _normalize_q(q: tuple[float, ...]) -> tuple[float, float, float, float]:
    n = math.sqrt(sum(c * c for c in q)) or 1.0
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _attitude_from_z(zx: float, zy: float, zz: float, yaw: float
                     ) -> tuple[float, float, float, float]:
    """Quaternion whose body z axis (down) is ``(zx, zy, zz)`` with heading ``yaw``."""
    cx, cy = math.cos(yaw), math.sin(yaw)
    # body y = z x x_c, normalised; body x = y x z
    yx, yy, yz = zy * 0.0 - zz * cy, zz * cx - zx * 0.0, zx * cy - zy * cx
    ny = math.sqrt(yx * yx + yy * yy + yz * yz) or 1.0
    yx, yy, yz = yx / ny, yy / ny, yz / ny
    xx, xy, xz = yy * zz - yz * zy, yz * zx - yx * zz, yx * zy - yy * zx
    return rot_to_quat((xx, yx, zx, xy, yy, zy, xz, yz, zz))


__all__ = ["Autopilot", "AutopilotConfig", "param_table", "quat_to_rot"]
