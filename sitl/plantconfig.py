"""Plant configuration (the SITL side): true parameters the companion never sees."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.config import REQUIRED, ConfigError, Schema, Spec, load, validate
from offboard.geometry import euler_to_rot
from sitl.actuators import RotorParams
from sitl.dynamics import Event, PlantParams, State, make_state
from sitl.rate_loop import RateLoopParams


def _f(default: Any = REQUIRED, lo: float | None = None, hi: float | None = None, *,
       lo_open: bool = False, unit: str = "", nullable: bool = False, doc: str = "") -> Spec:
    return Spec("float", default, lo, hi, lo_open, False, None, nullable, unit, doc)


def _v3(default: Any = REQUIRED, lo: float | None = None, hi: float | None = None, *,
        lo_open: bool = False, unit: str = "", nullable: bool = False) -> Spec:
    return Spec("vec3", default, lo, hi, lo_open, False, None, nullable, unit)


PLANT_SCHEMA: Schema = {
    "name": Spec("str", "plant"),
    "description": Spec("str", "", nullable=True),
    "mass_kg": _f(REQUIRED, 0.0, 1e4, lo_open=True, unit="kg"),
    "j_kg_m2": _v3(REQUIRED, 0.0, 1e3, lo_open=True, unit="kg m^2"),
    "b_v_m_s2": _v3((0.0, 0.0, 0.0), -100.0, 100.0, unit="m/s^2"),
    "g_m_s2": _f(9.8, 0.0, 100.0, lo_open=True, unit="m/s^2"),
    "physics_rate_hz": _f(1000.0, 10.0, 100000.0, unit="Hz"),
    "ground": Spec("bool", False),
    "actuators": {  # docs/plants.md
        "model": Spec("str", "lag", choices=("lag", "rotors"),
                      doc="lag: first-order lag on thrust and torques (motor_tau_s); rotors: "
                          "four rotors, speed lag, thrust ~ speed^2, speed limits"),
        "motor_tau_s": _f(0.0, 0.0, 1.0, unit="s"),
        "thrust_max_n": _f(None, 0.0, 1e5, lo_open=True, unit="N", nullable=True),
        "thrust_min_n": _f(None, -1e5, 1e5, unit="N", nullable=True),
        "torque_max_nm": _v3(None, 0.0, 1e4, lo_open=True, unit="N m", nullable=True),
        "thrust_curve": {
            "kind": Spec("str", "linear", choices=("linear", "quadratic")),
            "quad_a": _f(1.0, 0.0, 1.0),
        },
        "rotors": {  # model rotors: an X quadrotor, thrust_max_n with every rotor at w_max
            "arm_m": _f(None, 0.0, 100.0, lo_open=True, unit="m", nullable=True,
                        doc="centre to rotor"),
            "rotor_tau_s": _f(0.0, 0.0, 2.0, unit="s", doc="rotor speed's first-order lag"),
            "yaw_torque_per_thrust_m": _f(0.016, 0.0, 10.0, lo_open=True, unit="m",
                                          doc="km / kf"),
            "idle_frac": _f(0.05, 0.0, 0.9, doc="w_min / w_max"),
        },
        "drag_n_s_m": Spec("any", 0.0, doc="rotor drag F_body = -diag(d) R^T v: a number or "
                                           "[dx, dy, dz], each in [0, 1e4] N/(m/s)"),
        "cmd_delay_s": _f(0.0, 0.0, 1.0, unit="s", doc="transport delay of the command"),
        "thrust_sag": {  # battery sag: thrust and torques scale by 1 - frac min(t/over_s, 1)
            "frac": _f(0.0, 0.0, 0.9),
            "over_s": _f(60.0, 0.0, 1e6, lo_open=True, unit="s"),
        },
    },
    "autopilot": {
        "dialect": Spec("str", "px4", choices=("px4", "ardupilot")),
        "version": Spec("str", None, nullable=True, doc="e.g. 1.13.3; default per dialect"),
        "hover_mass_kg": _f(None, 0.0, 1e4, lo_open=True, unit="kg", nullable=True),
        "params": Spec("any", {}),
        "home_lla": Spec("vec3", None, nullable=True,
                         doc="[lat deg, lon deg, alt m AMSL]; default: the dialect's SITL home"),
        "statustext_gcs_only": Spec("bool", False),
        "ardupilot": {  # ArduCopter fidelity, each on by default (sitl.ardupilot)
            "attitude_target": Spec("bool", True),
            "spool": Spec("bool", True),
            "land_complete_state": Spec("bool", True),
        },
    },
    "noise": {
        "seed": Spec("int", 0, 0, 2**31 - 1),
        "pos_m": _f(0.0, 0.0, 10.0, unit="m"),
        "vel_m_s": _f(0.0, 0.0, 10.0, unit="m/s"),
        "att_rad": _f(0.0, 0.0, 1.0, unit="rad"),
        "rate_rad_s": _f(0.0, 0.0, 10.0, unit="rad/s"),
        # constant offset of the published velocity from the rate of the published position
        "vel_bias_ned_m_s": _v3((0.0, 0.0, 0.0), -10.0, 10.0, unit="m/s"),
    },
    "truth_log": {
        "path": Spec("str", None, nullable=True),
        "rate_hz": _f(100.0, 1.0, 100000.0, unit="Hz"),
    },
    "initial": {
        "pos_ned_m": _v3((0.0, 0.0, 0.0), -1e4, 1e4, unit="m"),
        "vel_ned_m_s": _v3((0.0, 0.0, 0.0), -1e3, 1e3, unit="m/s"),
        "euler_rad": _v3((0.0, 0.0, 0.0), -math.pi, math.pi, unit="rad"),
        "omega_frd_rad_s": _v3((0.0, 0.0, 0.0), -100.0, 100.0, unit="rad/s"),
    },
    "rate_loop": {
        "kp": _v3((60.0, 60.0, 30.0), 0.0, 1e5),
        "ki": _v3((100.0, 100.0, 30.0), 0.0, 1e5),
        "kd": _v3((0.0, 0.0, 0.0), 0.0, 1e3),
        "ff": _v3((0.0, 0.0, 0.0), 0.0, 1e3),
        "int_lim": _v3((10.0, 10.0, 5.0), 0.0, 1e5),
        "j_ap_kg_m2": _v3(None, 0.0, 1e3, lo_open=True, unit="kg m^2", nullable=True),
    },
    "events": Spec("any", []),
}

_EVENT_KINDS = {
    "mass_kg": ("mass", Spec("float", REQUIRED, 0.0, 1e4, lo_open=True, unit="kg")),
    "inertia_kg_m2": ("inertia", Spec("vec3", REQUIRED, 0.0, 1e3, lo_open=True, unit="kg m^2")),
    "disturbance_m_s2": ("disturbance", Spec("vec3", REQUIRED, -100.0, 100.0, unit="m/s^2")),
    "gust_m_s2": ("gust", Spec("vec3", REQUIRED, -100.0, 100.0, unit="m/s^2")),
}


@dataclass(frozen=True)
class PlantConfig:
    """A validated plant: parameters, physics rate, initial state, inner rate loop."""

    file: str
    name: str
    params: PlantParams
    physics_rate_hz: float
    initial_state: State
    rate_loop: RateLoopParams
    raw: dict[str, Any]


def _events(items: Any, file: str) -> tuple[Event, ...]:
    if not isinstance(items, list):
        raise ConfigError(file, "events", items, "must be a list of events")
    out = []
    for i, item in enumerate(items):
        key = f"events[{i}]"
        if not isinstance(item, dict):
            raise ConfigError(file, key, item, "must be a mapping such as {t_s: 20, mass_kg: 0.25}")
        kinds = [k for k in item if k in _EVENT_KINDS]
        if len(kinds) != 1:
            raise ConfigError(file, key, item, "needs exactly one of " + ", ".join(_EVENT_KINDS))
        kname = kinds[0]
        kind, vspec = _EVENT_KINDS[kname]
        # when: t_s (sim time) or after_takeoff_s (from the first lift-off), exactly one
        whens = [k for k in ("t_s", "after_takeoff_s") if k in item]
        if len(whens) != 1:
            raise ConfigError(file, key, item, "needs exactly one of t_s, after_takeoff_s")
        when = whens[0]
        schema: Schema = {when: Spec("float", REQUIRED, 0.0, 1e6, unit="s"), kname: vspec}
        if kind == "gust":
            schema["duration_s"] = Spec("float", REQUIRED, 0.0, 1e6, lo_open=True, unit="s")
        d = validate(item, schema, file, key + ".")
        out.append(Event(d[when], kind, d[kname], d.get("duration_s", 0.0),
                         after_takeoff=when == "after_takeoff_s"))
    return tuple(out)


def _drag(value: Any, file: str) -> tuple[float, float, float]:
    """``actuators.drag_n_s_m``: one number for the three axes, or three."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        spec = Spec("float", REQUIRED, 0.0, 1e4, unit="N/(m/s)")
        d = validate({"drag_n_s_m": value}, {"drag_n_s_m": spec}, file, "actuators.")
        return (d["drag_n_s_m"],) * 3
    if not isinstance(value, (list, tuple)):
        raise ConfigError(file, "actuators.drag_n_s_m", value,
                          "must be a number or [dx, dy, dz], each in [0, 1e4] N/(m/s)")
    spec = Spec("vec3", REQUIRED, 0.0, 1e4, unit="N/(m/s)")
    d = validate({"drag_n_s_m": value}, {"drag_n_s_m": spec}, file, "actuators.")
    dx, dy, dz = d["drag_n_s_m"]
    return (dx, dy, dz)


def _rotors(a: dict[str, Any], file: str) -> RotorParams | None:
    """The rotors of ``actuators.model: rotors`` (None for the lag model)."""
    if a["model"] != "rotors":
        return None
    r = a["rotors"]
    if a["thrust_max_n"] is None:
        raise ConfigError(file, "actuators.thrust_max_n", None,
                          "is required with actuators.model rotors: the thrust of the four "
                          "rotors at full speed")
    if r["arm_m"] is None:
        raise ConfigError(file, "actuators.rotors.arm_m", None,
                          "is required with actuators.model rotors: centre to rotor, m")
    return RotorParams(thrust_max_n=a["thrust_max_n"], arm_m=r["arm_m"],
                       rotor_tau_s=r["rotor_tau_s"],
                       yaw_torque_per_thrust_m=r["yaw_torque_per_thrust_m"],
                       idle_frac=r["idle_frac"])


def _build(d: dict[str, Any], file: str) -> PlantConfig:
    a = d["actuators"]
    rotors = _rotors(a, file)
    tmax = math.inf if a["thrust_max_n"] is None else a["thrust_max_n"]
    tmin = -math.inf if a["thrust_min_n"] is None else a["thrust_min_n"]
    if rotors is not None and a["thrust_min_n"] is None:
        tmin = rotors.thrust_min_n  # every rotor at idle
    if not tmin < tmax:
        raise ConfigError(file, "actuators.thrust_min_n", tmin,
                          f"must be < actuators.thrust_max_n = {tmax:g}")
    tq = a["torque_max_nm"]
    if tq is None and rotors is not None:
        tq = rotors.torque_max_nm()  # from the geometry
    sag = a["thrust_sag"]
    params = PlantParams(
        mass_kg=d["mass_kg"], j_kg_m2=d["j_kg_m2"], b_v_m_s2=d["b_v_m_s2"], g_m_s2=d["g_m_s2"],
        motor_tau_s=a["motor_tau_s"], thrust_max_n=tmax, thrust_min_n=tmin,
        torque_max_nm=tq or (math.inf, math.inf, math.inf),
        ground=d["ground"], events=_events(d["events"], file),
        actuator_model=a["model"], rotors=rotors, drag_n_s_m=_drag(a["drag_n_s_m"], file),
        cmd_delay_s=a["cmd_delay_s"], thrust_sag_frac=sag["frac"],
        thrust_sag_over_s=sag["over_s"],
    )
    ini = d["initial"]
    s0 = make_state(ini["pos_ned_m"], ini["vel_ned_m_s"], euler_to_rot(*ini["euler_rad"]),
                    ini["omega_frd_rad_s"])
    rl = d["rate_loop"]
    rlp = RateLoopParams(kp=rl["kp"], ki=rl["ki"], kd=rl["kd"], ff=rl["ff"], int_lim=rl["int_lim"],
                         j_ap_kg_m2=rl["j_ap_kg_m2"] or d["j_kg_m2"])
    return PlantConfig(file, d["name"], params, d["physics_rate_hz"], s0, rlp, d)


def load_plant(path: str | Path) -> PlantConfig:
    """Load and validate a plant YAML."""
    return load(path, PLANT_SCHEMA, _build)


DIALECT_VERSIONS = {"px4": (1, 13, 3), "ardupilot": (4, 5, 0)}


def autopilot_config(cfg: PlantConfig, dialect: str | None = None) -> Any:
    """The SITL's :class:`sitl.autopilot.AutopilotConfig` from a plant config.

    Needs finite ``actuators.thrust_max_n`` and ``actuators.torque_max_nm`` (with
    ``model: rotors`` the torques default to the geometry's): the MAVLink setpoints are
    normalized and the SITL scales them by these maxima.
    """
    from offboard.thrustcurve import ThrustCurve
    from sitl.autopilot import AutopilotConfig, known_param_names, param_table

    d = cfg.raw
    a = d["actuators"]
    file = cfg.file
    if a["thrust_max_n"] is None:
        raise ConfigError(file, "actuators.thrust_max_n", None,
                          "is required for the MAVLink SITL: normalized thrust is scaled by it")
    # given, or (model rotors) from the geometry
    torque_max = a["torque_max_nm"] if a["torque_max_nm"] is not None else (
        cfg.params.torque_max_nm if all(map(math.isfinite, cfg.params.torque_max_nm)) else None)
    if torque_max is None:
        raise ConfigError(file, "actuators.torque_max_nm", None,
                          "is required for the MAVLink SITL: normalized torques are scaled by it")
    ap = d["autopilot"]
    dia = dialect or ap["dialect"]
    if ap["version"] is None:
        version = DIALECT_VERSIONS[dia]
    else:
        try:
            parts = tuple(int(x) for x in ap["version"].split("."))
            if len(parts) != 3 or not all(0 <= x < 256 for x in parts):
                raise ValueError
        except ValueError:
            raise ConfigError(file, "autopilot.version", ap["version"],
                              "must be MAJOR.MINOR.PATCH, each 0..255") from None
        version = parts
    params = ap["params"]
    if not isinstance(params, dict):
        raise ConfigError(file, "autopilot.params", params, "must be a mapping NAME: value")
    known = {p.name: p for p in param_table(dia, cfg.rate_loop, version, torque_max)}
    others = known_param_names()  # the other dialect's (or version's): kept for it
    for name, value in params.items():
        p = known.get(name)
        if p is None and name in others:
            continue
        if p is None:
            import difflib

            close = difflib.get_close_matches(str(name), list(known), 1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(file, f"autopilot.params.{name}", value,
                              f"unknown {dia} parameter{hint}")
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(
            value) and p.lo <= value <= p.hi
        if not ok:
            raise ConfigError(file, f"autopilot.params.{name}", value,
                              f"must be a number in [{p.lo:g}, {p.hi:g}] {p.unit}".rstrip())
    tc = a["thrust_curve"]
    return AutopilotConfig(
        dialect=dia, version=version,
        thrust_curve=ThrustCurve(a["thrust_max_n"], tc["kind"], tc["quad_a"]),
        torque_max_nm=torque_max,
        hover_mass_kg=ap["hover_mass_kg"] or d["mass_kg"],
        rate_loop=cfg.rate_loop,
        param_overrides=tuple((k, float(v)) for k, v in params.items()),
        home_lla=_home(ap["home_lla"], file),
        statustext_gcs_only=ap["statustext_gcs_only"],
        ac_attitude_target=ap["ardupilot"]["attitude_target"],
        ac_spool=ap["ardupilot"]["spool"],
        ac_land_complete_state=ap["ardupilot"]["land_complete_state"],
    )


def _home(home: Any, file: str) -> tuple[float, float, float] | None:
    if home is None:
        return None
    lat, lon, alt = home
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and -500.0 <= alt <= 1e4):
        raise ConfigError(file, "autopilot.home_lla", list(home),
                          "must be [lat -90..90 deg, lon -180..180 deg, alt -500..10000 m]")
    return (float(lat), float(lon), float(alt))
