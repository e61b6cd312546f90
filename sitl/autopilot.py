"""The emulated flight controller, common core: parameters, arming, setpoints, inner loops.

Pure: no sockets, no clock. The server builds the dialect's autopilot with
:func:`make_autopilot` and calls the ``handle_*`` methods with the sim time of arrival
and ``step(t, dt)`` once per physics step. The dialects live in their own modules, each
written from the autopilot's source as read in ``docs/autopilot-conformance.md``:

* :mod:`sitl.px4` (:class:`sitl.px4.Px4Autopilot`): OFFBOARD entry and loss by
  version, THROTTLE_IGNORE, AUTO.TAKEOFF, AUTO.RTL.
* :mod:`sitl.ardupilot` (:class:`sitl.ardupilot.ArduCopterAutopilot`): GUIDED /
  GUIDED_NOGPS by version, motor spool, the rate path through an attitude target,
  angle boost, the land detector.

What both share, here: the parameter protocol (:class:`Param`), arming, the actuator
path (SET_ACTUATOR_CONTROL_TARGET group 0, normalized torques and thrust, scaled by
the configured maxima; real PX4 dropped it in 1.14, this SITL keeps it for both
dialects' offboard modes so the paper's torque output can be flown), and the inner
loops at the physics rate: a PID on body rates (:mod:`sitl.rate_loop`), a quaternion
attitude P loop, and a position / velocity loop with a moving target for the modes
that fly without a companion (hold, land, takeoff, return).

Rate-loop gains are served in the autopilot's own units: normalized torque (-1..1, the
mixer's input) per rad/s, as PX4's MC_*RATE_* and ArduPilot's ATC_RAT_* are; the
plant's ``rate_loop`` (angular acceleration per rad/s, times the autopilot's inertia
estimate) is converted with ``torque_max_nm``.

Every MAVLink number and mode is :mod:`offboard.link.protocol`'s. One file: the core's
parameters, modes, setpoints and inner loops share one state (the dialects subclass it),
so they are cohesive.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

from offboard.geometry import quat_to_rot, rot_to_quat, yaw_of
from offboard.link import protocol
from offboard.link.protocol import (
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_TAKEOFF,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
)
from offboard.thrustcurve import ThrustCurve
from offboard.types import Vec3
from sitl.dynamics import OMEGA, POS, PZ, R22, ROT, VEL, VZ, Plant
from sitl.rate_loop import RateLoop, RateLoopParams

# Auto-disarm delay when the dialect names none.
DEFAULT_DISARM_DELAY_S = 2.0
# On the ground, hold needs no thrust unless its target is more than this above.
HOLD_GROUND_MARGIN_M = 0.05
# Attitude loop: body-rate setpoints are clipped to +-MAX_RATE_SP_RAD_S.
MAX_RATE_SP_RAD_S = 6.0
# Hold / land: the vertical demand keeps at least this fraction of gravity (never a dive),
# and the climb-rate path divides by a cosine of the tilt (R22) of at least MIN_COS_TILT.
MIN_VERTICAL_G_FRACTION = 0.2
MIN_COS_TILT = 0.3
# STATUSTEXT.text holds 50 characters; longer texts go out in chunks (sitl.streams).
STATUSTEXT_LEN = 50
# Longest text an autopilot sends (PX4 mavlink_log: 127; ArduPilot: 50 x chunks).
STATUSTEXT_MAX = 127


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
    home_lla: tuple[float, float, float] | None = None  # None: the dialect's SITL home
    statustext_gcs_only: bool = False  # PX4: text only to links heartbeating as a GCS
    # ArduCopter fidelity, each switchable (plant autopilot.ardupilot): body rates through
    # the attitude target (else a plain rate PID, as this SITL had); the arming delay and
    # motor spool; EXTENDED_SYS_STATE from land_complete (IN_AIR once spooled)
    ac_attitude_target: bool = True
    ac_spool: bool = True
    ac_land_complete_state: bool = True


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
    thrust_norm: float = 0.0  # the message's thrust field as sent (clamped 0..1)


# --------------------------------------------------------------------------- rate gains
def rate_gain_params(names: tuple[tuple[str, str, str, str, str], ...], rl: RateLoopParams,
                     torque_max_nm: Vec3 | None, docs_units: str) -> list[Param]:
    """The plant's rate loop as the autopilot's parameters, in normalized torque units:
    P, I, D, FF and the integrator limit of axis i times ``J_ap[i] / torque_max[i]``."""
    out = []
    for i, axis in enumerate(names):
        k = _gain_scale(rl, torque_max_nm, i)
        vals = (rl.kp[i], rl.ki[i], rl.kd[i], rl.ff[i], rl.int_lim[i])
        docs = ("rate P", "rate I", "rate D", "rate feed-forward", "rate integrator limit")
        out += [Param(n, v * k, 0.0, 1e3, "", f"{d} ({docs_units})")
                for n, v, d in zip(axis, vals, docs)]
    return out


def _gain_scale(rl: RateLoopParams, torque_max_nm: Vec3 | None, i: int) -> float:
    tmax = torque_max_nm[i] if torque_max_nm is not None else math.inf
    return rl.j_ap_kg_m2[i] / tmax if math.isfinite(tmax) and tmax > 0 else 1.0


def param_table(dialect: str, rl: RateLoopParams, version: tuple[int, int, int] | None = None,
                torque_max_nm: Vec3 | None = None) -> list[Param]:
    """The parameters the dialect (at ``version``, default: the SITL's) serves."""
    from sitl.paramtables import ardupilot_params, px4_params

    if dialect == "px4":
        return px4_params(rl, version or (1, 13, 3), torque_max_nm)

    return ardupilot_params(rl, version or (4, 5, 0), torque_max_nm)


def known_param_names() -> frozenset[str]:
    """Every parameter name of any dialect and version: a plant may set the other
    dialect's parameters (they apply when it flies that dialect)."""
    rl = RateLoopParams()
    names: set[str] = set()
    for dialect, versions in (("px4", ((1, 13, 3), (1, 17, 0))),
                              ("ardupilot", ((4, 5, 0), (4, 8, 0)))):
        for v in versions:
            names |= {p.name for p in param_table(dialect, rl, v)}
    return frozenset(names)


def make_autopilot(plant: Plant, cfg: AutopilotConfig) -> Autopilot:
    """The emulated autopilot of ``cfg.dialect`` around ``plant``."""
    if cfg.dialect == "px4":
        from sitl.px4 import Px4Autopilot

        return Px4Autopilot(plant, cfg)
    if cfg.dialect == "ardupilot":
        from sitl.ardupilot import ArduCopterAutopilot

        return ArduCopterAutopilot(plant, cfg)
    raise ValueError(f"dialect must be px4 or ardupilot, got {cfg.dialect!r}")


# --------------------------------------------------------------------------- the core
@dataclass
class Autopilot:
    """What PX4 and ArduCopter share; :func:`make_autopilot` builds a dialect's."""

    plant: Plant
    cfg: AutopilotConfig
    armed: bool = False
    mode: tuple[int, int] = (0, 0)
    params: dict[str, float] = field(default_factory=dict)
    setpoint: Setpoint | None = None
    failsafe: str | None = None
    messages: list[tuple[int, str]] = field(default_factory=list)  # (severity, text) to send
    counters: dict[str, int] = field(default_factory=dict)
    home_ned: tuple[float, ...] = (0.0, 0.0, 0.0)
    takeoff_t: float | None = None  # sim time of the first lift-off after arming
    _schema: dict[str, Param] = field(default_factory=dict)
    _rate_names: frozenset[str] = frozenset()
    _rate: RateLoop = field(init=False)
    _sp_last_t: float = -1e9
    _hold_pos: tuple[float, ...] | None = None
    _hold_vel: Vec3 = (0.0, 0.0, 0.0)  # feed-forward of a moving hold target
    _hold_yaw: float = 0.0
    _fs_t: float = 0.0
    _ground_t: float | None = None
    _vz_int: float = 0.0
    _ctl: tuple[float, Vec3] = (0.0, (0.0, 0.0, 0.0))
    _last_rate_sp: Vec3 = (0.0, 0.0, 0.0)
    _last_q_sp: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    _was_on_ground: bool = True

    dialect: ClassVar[str] = ""
    rate_param_names: ClassVar[tuple[tuple[str, str, str, str, str], ...]] = ()
    rate_scale_names: ClassVar[tuple[str, ...]] = ()  # per axis: scales P, I, D (PX4's K)
    initial_mode: ClassVar[tuple[int, int]] = (0, 0)

    def __post_init__(self) -> None:
        if self.cfg.dialect != self.dialect:
            raise ValueError(f"{type(self).__name__} flies {self.dialect}, not "
                             f"{self.cfg.dialect!r}")
        self._schema = {p.name: p for p in param_table(
            self.dialect, self.cfg.rate_loop, self.cfg.version, self.cfg.torque_max_nm)}
        self._rate_names = frozenset((*(n for axis in self.rate_param_names for n in axis),
                                      *self.rate_scale_names))
        self.params = {p.name: p.default for p in self._schema.values()}
        known = None
        for name, value in self.cfg.param_overrides:
            if name not in self.params:
                known = known or known_param_names()
                if name in known:
                    continue  # the other dialect's (or version's) parameter
                raise ValueError(f"unknown autopilot parameter {name!r}")
            self.params[name] = float(value)
        # the plant's gains as configured (bit for bit), unless a parameter overrides them
        self._rate = RateLoop(self.cfg.rate_loop)
        if any(n in self._rate_names for n, _ in self.cfg.param_overrides):
            self._rate.params = self._rate_params()
        self.mode = self.initial_mode
        self.home_ned = self.plant.s[POS]
        self._was_on_ground = self.plant.on_ground
        self.counters = {"setpoints": 0, "setpoints_rejected": 0, "commands": 0}

    # ------------------------------------------------------------------ identity
    @property
    def autopilot_id(self) -> int:
        """MAV_AUTOPILOT of the dialect."""
        return protocol.autopilot_id(self.dialect)

    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode of the mode (:func:`offboard.link.protocol.pack_mode`)."""
        return protocol.pack_mode(self.dialect, self.mode)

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
        return protocol.mode_name(self.dialect, self.custom_mode())

    def landed_state(self) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        cat = self._category()
        if self.plant.on_ground:
            if cat == "takeoff" and self.armed:
                return MAV_LANDED_STATE_TAKEOFF
            return MAV_LANDED_STATE_ON_GROUND
        if cat == "land" or (cat == "rtl" and self._landing()):
            return MAV_LANDED_STATE_LANDING
        return MAV_LANDED_STATE_IN_AIR

    def _landing(self) -> bool:
        return False

    def version_int(self) -> int:
        """AUTOPILOT_VERSION.flight_sw_version (:func:`offboard.link.protocol.version_int`)."""
        return protocol.version_int(*self.cfg.version)

    def version_at_least(self, *v: int) -> bool:
        """Whether ``autopilot.version`` is ``v`` or newer."""
        return tuple(self.cfg.version) >= v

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
        """The rate loop from the parameters (normalized torque back to J-scaled units)."""
        g = self.params.get
        rl = self.cfg.rate_loop
        axes = self.rate_param_names

        ks = self.rate_scale_names

        def v(k: int, scaled: bool = False) -> Vec3:
            return tuple(g(axes[i][k], 0.0) / _gain_scale(rl, self.cfg.torque_max_nm, i)
                         * (g(ks[i], 1.0) if scaled and ks else 1.0)
                         for i in range(3))  # type: ignore[return-value]

        return RateLoopParams(kp=v(0, True), ki=v(1, True), kd=v(2, True), ff=v(3),
                              int_lim=v(4), j_ap_kg_m2=rl.j_ap_kg_m2)

    # ------------------------------------------------------------------ modes (dialect)
    def _category(self, mode: tuple[int, int] | None = None) -> str:
        """"offboard", "land", "hold", "takeoff", "rtl" or "off" (motors stopped)."""
        raise NotImplementedError

    def set_mode(self, t: float, mode: tuple[int, int], reason: str = "") -> int:
        """Switch mode; returns a MAV_RESULT."""
        raise NotImplementedError

    def handle_attitude_target(self, t: float, type_mask: int, q: tuple[float, ...],
                               rates: Vec3, thrust: float) -> bool:
        """SET_ATTITUDE_TARGET; returns False (and counts it) when the message is unusable."""
        raise NotImplementedError

    def _enter(self, t: float, mode: tuple[int, int], reason: str = "") -> None:
        self.mode = mode
        if self._category(mode) != "offboard":
            s = self.plant.s
            self._hold_pos = s[POS]
            self._hold_vel = (0.0, 0.0, 0.0)
            self._hold_yaw = yaw_of(s[ROT])  # type: ignore[arg-type]
            self._vz_int = 0.0
        if self._category(mode) != "land":
            self._ground_t = None
        if reason != "failsafe":
            self.failsafe = None
        self._on_enter(t, mode)
        self._say(MAV_SEVERITY_INFO,
                  f"mode {self.mode_name()}" + (f" ({reason})" if reason else ""))

    def _on_enter(self, t: float, mode: tuple[int, int]) -> None:
        """Dialect hook on a mode change."""

    def _say(self, severity: int, text: str) -> None:
        self.messages.append((severity, text[:STATUSTEXT_MAX]))

    def say(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT (the server sends it, in chunks)."""
        self._say(severity, text)

    # ------------------------------------------------------------------ commands
    def arm(self, t: float, arm: bool, force: bool) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM."""
        if arm:
            if self.armed:
                return MAV_RESULT_ACCEPTED
            refused = self._arm_refusal(t, force)
            if refused is not None:
                return refused
            if not self.plant.on_ground and not force and self.plant.params.ground:
                return MAV_RESULT_DENIED
            self.armed = True
            self._rate.reset()
            self._vz_int = 0.0
            self._ground_t = None
            self.takeoff_t = None
            self._was_on_ground = self.plant.on_ground
            self.home_ned = self.plant.s[POS]
            self._on_arm(t)
            self._say(MAV_SEVERITY_INFO, "Armed")
            return MAV_RESULT_ACCEPTED
        if not self.armed:
            return MAV_RESULT_ACCEPTED
        if not self.plant.on_ground and self.plant.params.ground and not force:
            self._say(MAV_SEVERITY_WARNING, "Disarming denied: not landed")
            return MAV_RESULT_DENIED
        self._disarm("commanded" if not force else "forced")
        return MAV_RESULT_ACCEPTED

    def _arm_refusal(self, t: float, force: bool) -> int | None:
        """Dialect hook: a MAV_RESULT refusing to arm, or None."""
        return None

    def _on_arm(self, t: float) -> None:
        """Dialect hook after arming."""

    def _disarm(self, why: str) -> None:
        self.armed = False
        self._rate.reset()
        self.failsafe = None
        self._say(MAV_SEVERITY_INFO, f"Disarmed ({why})")

    def land(self, t: float) -> int:
        """MAV_CMD_NAV_LAND: the dialect's land mode."""
        return self.set_mode(t, protocol.land_mode_of(self.dialect)[1], "land")

    def takeoff(self, t: float, alt_amsl_m: float) -> int | None:
        """MAV_CMD_NAV_TAKEOFF (param7 AMSL, NaN: default); None: not supported."""
        return None

    def return_to_launch(self, t: float) -> int | None:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH; None: not supported."""
        return None

    def on_heartbeat(self, t: float, sysid: int, mav_type: int) -> None:
        """A HEARTBEAT from another system (the GCS failsafe counts them)."""

    # ------------------------------------------------------------------ setpoints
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

    def _reject(self) -> bool:
        self.counters["setpoints_rejected"] += 1
        return False

    def _accept(self, t: float, sp: Setpoint) -> None:
        self._sp_last_t = t
        self.setpoint = sp
        self.counters["setpoints"] += 1

    # ------------------------------------------------------------------ stepping
    def step(self, t: float, dt: float) -> None:
        """One physics step at sim time ``t``: failsafes, the mode's control, the plant."""
        self._failsafes(t)
        thrust, torque = self._control(t, dt) if self.armed else self._disarmed(dt)
        self._ctl = (thrust, torque)
        self.plant.step(thrust, torque, dt)
        on_g = self.plant.on_ground
        if self.armed and self.takeoff_t is None and self._was_on_ground and not on_g:
            self.takeoff_t = t + dt
        self._was_on_ground = on_g
        self._auto_disarm(t + dt)

    def _disarmed(self, dt: float) -> tuple[float, Vec3]:
        self._rate.update(self.plant.s[OMEGA], (0.0, 0.0, 0.0), dt, active=False)
        return 0.0, (0.0, 0.0, 0.0)

    def _failsafes(self, t: float) -> None:
        """Dialect hook: loss-of-setpoint and other failsafes."""

    def _auto_disarm(self, t: float) -> None:
        """Disarm after the dialect's delay on the ground in a land mode."""
        if not self.armed or not self.plant.on_ground or not self._disarm_here():
            self._ground_t = None
            return
        if self._ground_t is None:
            self._ground_t = t
        if self._disarm_delay() >= 0 and t - self._ground_t >= self._disarm_delay():
            self._disarm("landed")

    def _disarm_here(self) -> bool:
        return self._category() == "land"

    def _disarm_delay(self) -> float:
        return DEFAULT_DISARM_DELAY_S

    def _control(self, t: float, dt: float) -> tuple[float, Vec3]:
        raise NotImplementedError

    # ------------------------------------------------------------------ inner loops
    def _rates_to_torque(self, omega: Sequence[float], rate_sp: Vec3, dt: float) -> Vec3:
        self._last_rate_sp = rate_sp
        return self._rate.update(omega, rate_sp, dt, active=not self.plant.on_ground)

    def _gains(self) -> dict[str, Any]:
        """xy_p, xy_v, z_p, z_v, z_i, tilt (rad), att (roll, pitch, yaw P)."""
        raise NotImplementedError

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
        """Position hold (climb None) or descent at ``-climb`` with horizontal hold; the hold
        target may move (``_hold_vel`` is then its velocity, fed forward)."""
        s = self.plant.s
        if self._hold_pos is None:
            self._hold_pos = s[POS]
            self._hold_yaw = yaw_of(s[ROT])  # type: ignore[arg-type]
        if self.plant.on_ground and (
                climb is not None or self._hold_pos[2] >= s[PZ] - HOLD_GROUND_MARGIN_M):
            self._rate.update(s[OMEGA], (0.0, 0.0, 0.0), dt, active=False)
            self._vz_int = 0.0
            return 0.0, (0.0, 0.0, 0.0)
        g = self._gains()
        hx, hy, hz = self._hold_pos
        px, py, pz = s[POS]
        vx, vy, vz = s[VEL]
        fvx, fvy, fvz = self._hold_vel
        vsx = g["xy_p"] * (hx - px) + fvx
        vsy = g["xy_p"] * (hy - py) + fvy
        vsz = g["z_p"] * (hz - pz) + fvz if climb is None else -climb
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
        q_sp = attitude_from_z(fx / n, fy / n, fz / n, self._hold_yaw)
        return self._attitude_control(dt, q_sp, None, thrust)

    def _move_target(self, goal: Vec3, v_xy: float, v_up: float, v_dn: float,
                     dt: float) -> bool:
        """Move the hold target toward ``goal`` at most at these speeds (m/s); returns
        whether it has arrived. Used by takeoff and return."""
        if self._hold_pos is None:
            self._hold_pos = self.plant.s[POS]
        hx, hy, hz = self._hold_pos
        dx, dy, dz = goal[0] - hx, goal[1] - hy, goal[2] - hz
        d = math.hypot(dx, dy)
        vx = vy = 0.0
        if d > 1e-9:
            step = min(d, v_xy * dt)
            vx, vy = dx / d * step / dt, dy / d * step / dt
        vmax = v_dn if dz > 0 else v_up
        stepz = max(-vmax * dt, min(vmax * dt, dz))
        self._hold_pos = (hx + vx * dt, hy + vy * dt, hz + stepz)
        self._hold_vel = (vx, vy, stepz / dt)
        return d <= 1e-6 and abs(dz) <= 1e-6

    def _attitude_control(self, dt: float, q_sp: tuple[float, ...], yaw_rate: float | None,
                          thrust: float) -> tuple[float, Vec3]:
        s = self.plant.s
        rate_sp = self._attitude_rates(q_sp, yaw_rate)
        return thrust, self._rates_to_torque(s[OMEGA], rate_sp, dt)

    def _attitude_rates(self, q_sp: tuple[float, ...], yaw_rate: float | None) -> Vec3:
        """P on the error quaternion q^-1 q_sp, clipped to +-MAX_RATE_SP_RAD_S."""
        s = self.plant.s
        q = rot_to_quat(s[ROT])  # type: ignore[arg-type]
        self._last_q_sp = tuple(q_sp)  # type: ignore[assignment]
        w1, x1, y1, z1 = q[0], -q[1], -q[2], -q[3]
        w2, x2, y2, z2 = normalize_q(q_sp)
        ew = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
        ex = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
        ey = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
        ez = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
        sgn = 2.0 if ew >= 0.0 else -2.0
        kr, kp, ky = self._gains()["att"]
        rate_sp = (sgn * kr * ex, sgn * kp * ey, sgn * ky * ez + (yaw_rate or 0.0))
        lim = MAX_RATE_SP_RAD_S
        return (max(-lim, min(lim, rate_sp[0])), max(-lim, min(lim, rate_sp[1])),
                max(-lim, min(lim, rate_sp[2])))

    def attitude_target(self) -> tuple[tuple[float, ...], Vec3, float]:
        """The setpoint in use now, for ATTITUDE_TARGET: (q, body rates, thrust N)."""
        return self._last_q_sp, self._last_rate_sp, self._ctl[0]

    def actuator_output(self) -> tuple[float, Vec3]:
        """Thrust (N) and torque (N m) commanded to the motors in the last step."""
        return self._ctl


# --------------------------------------------------------------------------- quaternions
def normalize_q(q: tuple[float, ...]) -> tuple[float, float, float, float]:
    """``q / |q|`` (the identity for a zero quaternion)."""
    n = math.sqrt(sum(c * c for c in q)) or 1.0
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def q_mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Hamilton product ``a b``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def q_from_axis_angle(v: Vec3) -> tuple[float, float, float, float]:
    """Rotation of ``|v|`` about ``v``."""
    a = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if a < 1e-12:
        return (1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2])
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), v[0] * s, v[1] * s, v[2] * s)


def q_to_axis_angle(q: tuple[float, ...]) -> Vec3:
    """Rotation vector of ``q`` (shortest way)."""
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    a = 2.0 * math.atan2(n, w) / n
    return (x * a, y * a, z * a)


def attitude_from_z(zx: float, zy: float, zz: float, yaw: float
                    ) -> tuple[float, float, float, float]:
    """Quaternion whose body z axis (down) is ``(zx, zy, zz)`` with heading ``yaw``."""
    cx, cy = math.cos(yaw), math.sin(yaw)
    # body y = z x x_c, normalised; body x = y x z
    yx, yy, yz = zy * 0.0 - zz * cy, zz * cx - zx * 0.0, zx * cy - zy * cx
    ny = math.sqrt(yx * yx + yy * yy + yz * yz) or 1.0
    yx, yy, yz = yx / ny, yy / ny, yz / ny
    xx, xy, xz = yy * zz - yz * zy, yz * zx - yx * zz, yx * zy - yy * zx
    return rot_to_quat((xx, yx, zx, xy, yy, zy, xz, yz, zz))


__all__ = ["Autopilot", "AutopilotConfig", "Param", "Setpoint", "attitude_from_z",
           "make_autopilot", "param_table", "quat_to_rot"]
