"""Campaign files: the schema, loading (validated like every config, one-line errors) and
the expansion of a campaign into its runs. One cohesive file: the campaign schema sits
next to the expansion it drives.

A campaign names a base mission and plant, the controllers, the parameters to vary and
the number of seeds (``docs/campaigns.md``). A parameter overrides one or more dotted keys
of the mission (``mission.controller.delta``) or the plant (``plant.events[0].mass_kg``)
with a draw (``uniform``, ``normal``, ``choice``, ``scale``) or a ``grid``; grids form a
cartesian product, and each grid point is flown by every controller with every seed.

Every run is deterministic from the campaign and its seed: each draw comes from its own
stream, seeded by (``seed_base``, seed, parameter name), so a run's draws do not depend on
the controller, the grid point or the other parameters (the controllers are compared on
the same vehicles). Streams are :class:`random.Random`'s ``random()``, whose output Python
keeps stable across versions; the seed also sets the plant's ``noise.seed``.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import random
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from offboard.config import REQUIRED, ConfigError, Mission, Schema, Spec, load_yaml, validate
from offboard.config.mission import CONTROLLER_SCHEMA, MISSION_SCHEMA
from offboard.config.schema import clip_text
from sitl.plantconfig import PLANT_SCHEMA, PlantConfig

KINDS = ("uniform", "normal", "choice", "scale", "grid")
MAX_RUNS = 1_000_000
MAX_PARAMETERS = 50

CAMPAIGN_SCHEMA: Schema = {
    "name": Spec("str", None, nullable=True, doc="default: the file's stem"),
    "description": Spec("str", "", nullable=True),
    "mission": Spec("str", None, nullable=True,
                    doc="mission YAML, relative to this file or to the package configs "
                        "(missions/paper_cargo.yaml); or vehicles"),
    "plant": Spec("str", None, nullable=True, doc="plant YAML, found the same way"),
    "vehicles": Spec("any", None, nullable=True,
                     doc="instead of mission and plant: a list of {name, mission, plant}, "
                         "each flown with every controller, grid point and seed"),
    "controllers": Spec("any", ["backstepping"],
                        doc="controller.kind values: backstepping, nonadaptive, se3, cascade"),
    "seeds": Spec("int", 1, 1, 100_000, doc="seeds per grid point and controller"),
    "seed_base": Spec("int", 0, 0, 2**31 - 1, doc="the first seed"),
    "overrides": Spec("any", {}, doc="fixed dotted-key values applied to every run"),
    "parameters": Spec("any", [], doc="the varied parameters"),
    "report": {
        "worst": Spec("int", 3, 0, 20, doc="the worst runs re-flown for their trajectories"),
    },
}

_PAIR = Spec("vec2", None, -1e9, 1e9, nullable=True)
VEHICLE_SCHEMA: Schema = {
    "name": Spec("str", None, nullable=True, doc="default: the plant file's stem"),
    "mission": Spec("str", REQUIRED),
    "plant": Spec("str", REQUIRED),
}
_NAME_RE = re.compile(r"[A-Za-z0-9_.]{1,40}")

PARAMETER_SCHEMA: Schema = {
    "key": Spec("str", None, nullable=True, doc="one dotted key: mission.X or plant.X"),
    "keys": Spec("any", None, nullable=True, doc="several dotted keys set together"),
    "name": Spec("str", None, nullable=True, doc="the results column (default: the key)"),
    "uniform": _PAIR,
    "normal": _PAIR,
    "scale": _PAIR,
    "choice": Spec("any", None, nullable=True),
    "grid": Spec("any", None, nullable=True),
}

_KEY_RE = re.compile(r"(mission|plant)((?:\.[A-Za-z_][A-Za-z0-9_]*(?:\[[0-9]{1,6}\])*)+)")
_TOKEN_RE = re.compile(r"\.([A-Za-z_][A-Za-z0-9_]*)|\[([0-9]+)\]")

Path_ = tuple[str | int, ...]


def parse_key(key: str) -> tuple[str, Path_]:
    """``plant.events[0].mass_kg`` -> ("plant", ("events", 0, "mass_kg"))."""
    m = _KEY_RE.fullmatch(key)
    if m is None:
        raise ValueError("must be a dotted key starting with mission. or plant. (such as "
                         "plant.mass_kg, plant.events[0].mass_kg, mission.controller.delta)")
    return m.group(1), tuple(n if n else int(i) for n, i in _TOKEN_RE.findall(m.group(2)))


def get_path(doc: Any, path: Path_) -> Any:
    """The value at ``path`` in a validated config (KeyError / IndexError if absent)."""
    for tok in path:
        doc = doc[tok]
    return doc


def set_path(doc: dict[str, Any], path: Path_, value: Any) -> None:
    """Set ``path`` in a YAML document, creating the mappings on the way."""
    node: Any = doc
    for i, tok in enumerate(path[:-1]):
        nxt = path[i + 1]
        if isinstance(tok, int):
            if not isinstance(node, list) or tok >= len(node):
                have = len(node) if isinstance(node, list) else 0
                raise IndexError(f"index [{tok}] is out of range (the list has {have} items)")
            if not isinstance(node[tok], (dict, list)):
                node[tok] = {} if isinstance(nxt, str) else []
            node = node[tok]
        else:
            if not isinstance(node.get(tok), (dict, list)):
                node[tok] = {}
            node = node[tok]
    last = path[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            have = len(node) if isinstance(node, list) else 0
            raise IndexError(f"index [{last}] is out of range (the list has {have} items)")
        node[last] = value
    else:
        if not isinstance(node, dict):
            raise IndexError(f"{last} is set inside a list, not a mapping")
        node[last] = value


@dataclass(frozen=True)
class Parameter:
    """One varied parameter: its results column, the keys it sets, how it varies."""

    name: str
    keys: tuple[str, ...]
    kind: str  # one of KINDS
    args: tuple[Any, ...]  # (lo, hi) / (mean, sd) / choices / grid values

    def draw(self, rng: random.Random, base: Any) -> Any:
        """The drawn quantity (the factor for ``scale``) for a base value ``base``."""
        if self.kind == "choice":
            return self.args[min(len(self.args) - 1, int(rng.random() * len(self.args)))]
        if self.kind == "scale":
            lo, hi = self.args
            return lo + (hi - lo) * rng.random()
        if isinstance(base, (list, tuple)):  # a vector: each component drawn
            return [self._one(rng) for _ in base]
        return self._one(rng)

    def _one(self, rng: random.Random) -> float:
        a, b = self.args
        if self.kind == "uniform":
            return a + (b - a) * rng.random()
        # normal: Box-Muller from random() (stable across Python versions)
        u1, u2 = 1.0 - rng.random(), rng.random()
        return a + b * math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)

    def applied(self, quantity: Any, bases: list[Any]) -> list[Any]:
        """The value each key is set to for a drawn (or grid) ``quantity``."""
        if self.kind == "scale":
            return [[quantity * x for x in b] if isinstance(b, (list, tuple)) else quantity * b
                    for b in bases]
        if len(self.keys) > 1 and self.kind in ("grid", "choice"):
            return list(quantity)
        return [quantity] * len(self.keys)


@dataclass(frozen=True)
class Run:
    """One run: its id, seed, controller, the recorded inputs and the overrides it applies."""

    run_id: str
    seed: int
    controller: str
    inputs: tuple[tuple[str, Any], ...]
    overrides: tuple[tuple[str, Any], ...]
    vehicle: str = ""


@dataclass(frozen=True)
class Vehicle:
    """A base mission and plant: their files, their YAML documents, the base values of the
    varied keys (``bases``: key -> value with the fixed overrides applied)."""

    name: str
    mission_file: str
    plant_file: str
    mission_doc: dict[str, Any]
    plant_doc: dict[str, Any]
    bases: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file (see the module docstring)."""

    file: str
    name: str
    description: str
    hash: str
    vehicles: tuple[Vehicle, ...]
    controllers: tuple[str, ...]
    seeds: int
    seed_base: int
    overrides: tuple[tuple[str, Any], ...]
    parameters: tuple[Parameter, ...]
    worst: int

    @property
    def input_columns(self) -> list[str]:
        return [p.name for p in self.parameters]

    def vehicle(self, name: str = "") -> Vehicle:
        """The vehicle called ``name`` (the first when ``name`` is empty)."""
        return next((v for v in self.vehicles if v.name == name), self.vehicles[0])

    def grid_points(self) -> list[tuple[Any, ...]]:
        grids = [p.args for p in self.parameters if p.kind == "grid"]
        return list(itertools.product(*grids))

    def n_runs(self) -> int:
        n = len(self.controllers) * self.seeds * len(self.vehicles)
        for p in self.parameters:
            if p.kind == "grid":
                n *= len(p.args)
        return n


def controller_overrides(kind: str) -> list[tuple[str, Any]]:
    """The mission keys a ``controllers`` entry sets: ``controller.kind`` once the mission
    schema has it; until then backstepping / nonadaptive are ``controller.adaptive`` and any
    other kind is passed as ``controller.kind`` for the mission loader to refuse."""
    if "kind" in CONTROLLER_SCHEMA or kind not in ("backstepping", "nonadaptive"):
        out: list[tuple[str, Any]] = [("mission.controller.kind", kind)]
        alias = CONTROLLER_SCHEMA.get("adaptive")
        if "kind" in CONTROLLER_SCHEMA and isinstance(alias, Spec) and alias.nullable:
            out.append(("mission.controller.adaptive", None))  # the base's alias would clash
        return out
    return [("mission.controller.adaptive", kind == "backstepping")]


Overrides = tuple[tuple[str, Any], ...] | list[tuple[str, Any]]


def run_docs(c: Campaign, overrides: Overrides, vehicle: str = "") -> dict[str, dict[str, Any]]:
    """The mission and plant YAML documents of a run: the base ones with ``overrides``."""
    v = c.vehicle(vehicle)
    docs = {"mission": copy.deepcopy(v.mission_doc), "plant": copy.deepcopy(v.plant_doc)}
    for key, value in overrides:
        root, path = parse_key(key)
        set_path(docs[root], path, copy.deepcopy(value))
    return docs


def build_configs(c: Campaign, overrides: Overrides, vehicle: str = ""
                  ) -> tuple[Mission, PlantConfig]:
    """The mission and plant of a run: the base documents with ``overrides`` applied,
    validated and built by the mission and plant loaders (ConfigError if refused)."""
    from offboard.config.mission import _build_mission
    from sitl.plantconfig import _build as _build_plant

    docs = run_docs(c, overrides, vehicle)
    v = c.vehicle(vehicle)
    # the loaders' own validate + build, on documents instead of files (offboard.config.load);
    # a mission is built once per document (``gains: auto`` designs the gains: seconds)
    key = v.mission_file + "\0" + json.dumps(docs["mission"], sort_keys=True, default=str)
    mission = _MISSIONS.get(key)
    if mission is None:
        mission = _build_mission(validate(docs["mission"], MISSION_SCHEMA, v.mission_file),
                                 v.mission_file)
        if len(_MISSIONS) >= 64:
            _MISSIONS.pop(next(iter(_MISSIONS)))
        _MISSIONS[key] = mission
    plant = _build_plant(validate(docs["plant"], PLANT_SCHEMA, v.plant_file), v.plant_file)
    return mission, plant


_MISSIONS: dict[str, Mission] = {}  # built missions (frozen) by document, per process


def _resolve(value: str, here: Path, file: str, key: str) -> Path:
    from offboard.cli import configs_dir

    p = Path(value)
    for cand in ([p] if p.is_absolute() else [here / p, configs_dir() / p]):
        if cand.is_file():
            return cand
    raise ConfigError(file, key, value, f"file not found (looked relative to {here} and to "
                                        f"the package configs {configs_dir()})")


def _parameter(i: int, item: Any, file: str) -> Parameter:
    pre = f"parameters[{i}]."
    d = validate(item, PARAMETER_SCHEMA, file, pre)
    where = f"parameters[{i}]"
    if (d["key"] is None) == (d["keys"] is None):
        raise ConfigError(file, where, item, "needs exactly one of key (one dotted key) or "
                                             "keys (a list of dotted keys set together)")
    keys = [d["key"]] if d["key"] is not None else d["keys"]
    kk = pre + ("key" if d["key"] is not None else "keys")
    if not isinstance(keys, list) or not keys or not all(isinstance(k, str) for k in keys):
        raise ConfigError(file, kk, keys, "must be a non-empty list of dotted keys")
    for k in keys:
        try:
            parse_key(k)
        except ValueError as exc:
            raise ConfigError(file, kk, k, str(exc)) from None
    kinds = [k for k in KINDS if d[k] is not None]
    if len(kinds) != 1:
        raise ConfigError(file, where, item, "needs exactly one of " + ", ".join(KINDS))
    kind = kinds[0]
    arg = d[kind]
    if kind in ("uniform", "scale"):
        if not arg[0] <= arg[1]:
            raise ConfigError(file, pre + kind, list(arg), "must be [lo, hi] with lo <= hi")
    elif kind == "normal":
        if not arg[1] >= 0:
            raise ConfigError(file, pre + kind, list(arg), "must be [mean, sd] with sd >= 0")
    else:
        if not isinstance(arg, list) or not arg or len(arg) > 10_000:
            raise ConfigError(file, pre + kind, arg, "must be a non-empty list of values "
                                                     "(at most 10000)")
        if len(keys) > 1 and not all(isinstance(v, list) and len(v) == len(keys) for v in arg):
            raise ConfigError(file, pre + kind, arg, f"must list, for each value, one entry "
                                                     f"per key ({len(keys)} keys)")
    name = d["name"] or (keys[0] if len(keys) == 1 else None)
    if name is None:
        raise ConfigError(file, pre + "name", None, "is required with several keys: the "
                                                    "results column's name")
    return Parameter(name, tuple(keys), kind, tuple(arg))


def _probe(c: Campaign, v: Vehicle, extra: list[tuple[str, Any]], file: str, key: str,
           value: Any, where_key: tuple[str, Any] | None = None, build: bool = True) -> None:
    """Build the configs of ``extra`` on top of the fixed overrides (``build`` False: the
    mission through its schema only); a refusal names the campaign key (``where_key``, the
    parameter's key entry, when the key itself is wrong)."""
    try:
        if build:
            build_configs(c, list(c.overrides) + extra, v.name)
        else:
            doc = run_docs(c, list(c.overrides) + extra, v.name)["mission"]
            validate(doc, MISSION_SCHEMA, v.mission_file)
    except ConfigError as exc:
        what = "mission" if exc.file == v.mission_file else "plant"
        if len(c.vehicles) > 1:
            what = f"{v.name} {what}"
        if where_key is not None and str(exc.allowed).startswith("unknown key"):
            key, value = where_key
        raise ConfigError(file, key, value, f"gives the {what} {exc.key} = "
                          f"{clip_text(repr(exc.value), 60)}, which its loader refuses: "
                          f"{exc.allowed}") from None
    except (IndexError, KeyError, ValueError, TypeError) as exc:
        if where_key is not None:
            key, value = where_key
        raise ConfigError(file, key, value, f"cannot be applied: {exc}") from None


def _base(c: Campaign, v_: Vehicle, key: str, file: str, where: str, kind: str) -> Any:
    root, path = parse_key(key)
    mission, plant = build_configs(c, list(c.overrides), v_.name)
    doc = plant.raw if root == "plant" else mission.raw
    if root == "mission" and path[:1] == ("trajectory",):
        doc, path = mission.trajectory, path[1:]
    try:
        v = get_path(doc, path)
    except (KeyError, IndexError, TypeError):
        v = None
    if kind == "scale":
        nums = v if isinstance(v, (list, tuple)) else [v]
        if v is None or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                for x in nums):
            raise ConfigError(file, where, key, f"scale needs a numeric base value; the base "
                                                f"{root} of {v_.name} has {v!r} there")
    return list(v) if isinstance(v, tuple) else v


def load_campaign(path: str | Path) -> Campaign:
    """Load and validate a campaign file: every key, every controller and the extreme
    values of every parameter go through the mission and plant loaders now, so a bad
    campaign fails at load with one line rather than in its runs."""
    file = str(path)
    raw = load_yaml(path)
    d = validate(raw, CAMPAIGN_SCHEMA, file)
    here = Path(file).resolve().parent
    vehicles = _vehicles(d, here, file)
    ctrls = d["controllers"]
    if (not isinstance(ctrls, list) or not ctrls
            or not all(isinstance(k, str) and k for k in ctrls)):
        raise ConfigError(file, "controllers", ctrls, "must be a non-empty list of "
                          "controller.kind values (backstepping, nonadaptive, se3, cascade)")
    if len(set(ctrls)) != len(ctrls):
        raise ConfigError(file, "controllers", ctrls, "lists a controller twice")
    ov = d["overrides"] or {}
    if not isinstance(ov, dict):
        raise ConfigError(file, "overrides", ov, "must be a mapping of dotted keys to values")
    for k in ov:
        try:
            parse_key(str(k))
        except ValueError as exc:
            raise ConfigError(file, f"overrides.{k}", ov[k], str(exc)) from None
    items = d["parameters"] or []
    if not isinstance(items, list) or len(items) > MAX_PARAMETERS:
        raise ConfigError(file, "parameters", items, f"must be a list of at most "
                                                     f"{MAX_PARAMETERS} parameters")
    params = tuple(_parameter(i, it, file) for i, it in enumerate(items))
    names = [p.name for p in params]
    for i, n in enumerate(names):
        if n in names[:i] or n in ("run_id", "seed", "controller", "vehicle"):
            raise ConfigError(file, f"parameters[{i}].name", n, "names a results column "
                                                                "already taken")
    h = hashlib.sha256(Path(file).read_bytes())
    for v in vehicles:
        for f in (v.mission_file, v.plant_file):
            h.update(Path(f).read_bytes())
    c = Campaign(
        file=file, name=d["name"] or Path(file).stem, description=d["description"] or "",
        hash=h.hexdigest()[:16], vehicles=vehicles, controllers=tuple(ctrls),
        seeds=d["seeds"], seed_base=d["seed_base"],
        overrides=tuple((str(k), v) for k, v in ov.items()), parameters=params,
        worst=d["report"]["worst"])
    if c.n_runs() > MAX_RUNS:
        raise ConfigError(file, "seeds", c.seeds, f"gives {c.n_runs()} runs with the grids "
                                                  f"and controllers, more than {MAX_RUNS}")
    return replace(c, vehicles=tuple(_check_vehicle(c, v, file) for v in c.vehicles))


def _vehicles(d: dict[str, Any], here: Path, file: str) -> tuple[Vehicle, ...]:
    """``mission`` + ``plant``, or ``vehicles``: the base missions and plants."""
    items = d["vehicles"]
    if items is None:
        for k in ("mission", "plant"):
            if d[k] is None:
                raise ConfigError(file, k, None, "is required (a YAML file), unless vehicles "
                                                 "lists {name, mission, plant} pairs")
        items, pre = [{"mission": d["mission"], "plant": d["plant"]}], ""
    else:
        if d["mission"] is not None or d["plant"] is not None:
            raise ConfigError(file, "vehicles", items, "replaces mission and plant: give "
                                                       "either, not both")
        if not isinstance(items, list) or not items or len(items) > 100:
            raise ConfigError(file, "vehicles", items, "must be a list of 1 to 100 "
                                                       "{name, mission, plant}")
        pre = "vehicles[{i}]."
    out: list[Vehicle] = []
    for i, item in enumerate(items):
        p = pre.format(i=i)
        v = validate(item, VEHICLE_SCHEMA, file, p)
        mfile = _resolve(v["mission"], here, file, p + "mission")
        pfile = _resolve(v["plant"], here, file, p + "plant")
        name = v["name"] or pfile.stem
        if not _NAME_RE.fullmatch(name) or name in [o.name for o in out]:
            raise ConfigError(file, p + "name", name, "must be a new name of 1 to 40 letters, "
                                                      "digits, _ or . (it goes in run ids)")
        out.append(Vehicle(name, str(mfile), str(pfile), load_yaml(mfile), load_yaml(pfile)))
    return tuple(out)


def _check_vehicle(c: Campaign, v: Vehicle, file: str) -> Vehicle:
    """Probe the overrides, each controller and each parameter's extreme values on ``v``;
    returns ``v`` with the base values of the varied keys."""
    _probe(c, v, [], file, "overrides", dict(c.overrides))
    for i, kind in enumerate(c.controllers):  # built on the first vehicle, checked on all
        _probe(c, v, controller_overrides(kind), file, f"controllers[{i}]", kind,
               build=v is c.vehicles[0])
    bases: dict[str, Any] = {}
    for i, p in enumerate(c.parameters):
        where = f"parameters[{i}].{'key' if len(p.keys) == 1 else 'keys'}"
        for k in p.keys:
            bases[k] = _base(c, v, k, file, where, p.kind)
        probes = (list(p.args) if p.kind in ("grid", "choice") else
                  [p.args[0]] if p.kind == "normal" else list(p.args))
        for q in probes:
            applied = p.applied(q, [bases[k] for k in p.keys])
            if p.kind in ("uniform", "normal"):
                applied = [[a] * len(b) if isinstance(b, list) else a
                           for a, b in zip(applied, [bases[k] for k in p.keys])]
            _probe(c, v, list(zip(p.keys, applied)), file, f"parameters[{i}].{p.kind}", q,
                   (where, p.keys[0] if len(p.keys) == 1 else list(p.keys)))
    return replace(v, bases=bases)


def _stream(c: Campaign, seed: int, name: str) -> random.Random:
    digest = hashlib.sha256(f"{c.seed_base}/{seed}/{name}".encode()).digest()
    return random.Random(int.from_bytes(digest[:8], "big"))


def expand(c: Campaign) -> list[Run]:
    """Every run of the campaign, in a fixed order (grid point, seed, vehicle, controller).
    A seed's draws are the same for every vehicle (a factor for ``scale``) and controller."""
    points = c.grid_points()
    wg, ws = len(str(max(0, len(points) - 1))), len(str(max(0, c.seeds - 1)))
    user_noise = any(k == "plant.noise.seed" for k, _ in c.overrides) or any(
        "plant.noise.seed" in p.keys for p in c.parameters)
    runs = []
    for gi, point in enumerate(points):
        for s in range(c.seeds):
            seed = c.seed_base + s
            quantities: list[Any] = []
            grid = iter(point)
            for p in c.parameters:
                base = c.vehicles[0].bases.get(p.keys[0])
                quantities.append(next(grid) if p.kind == "grid" else
                                  p.draw(_stream(c, seed, p.name), base))
            inputs = tuple((p.name, q) for p, q in zip(c.parameters, quantities))
            for v in c.vehicles:
                sets: list[tuple[str, Any]] = list(c.overrides)
                if not user_noise:
                    sets.append(("plant.noise.seed", seed % 2**31))
                for p, q in zip(c.parameters, quantities):
                    sets += list(zip(p.keys, p.applied(q, [v.bases.get(k) for k in p.keys])))
                pre = f"{v.name}-" if len(c.vehicles) > 1 else ""
                for kind in c.controllers:
                    runs.append(Run(f"{pre}{kind}-g{gi:0{wg}d}-s{s:0{ws}d}", seed, kind, inputs,
                                    tuple(sets + controller_overrides(kind)), v.name))
    return runs

