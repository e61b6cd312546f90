"""The one place a controller is built from a mission (``controller.kind``,
``docs/baselines.md``): the runner and the offline simulator both call
:func:`make_controller`.

* ``backstepping``: the paper's adaptive law (:mod:`offboard.control.backstepping`);
* ``nonadaptive``: the same law with adaptation off (``ControllerParams.adaptive`` False:
  the estimates stay at ``controller.initial``);
* ``se3``: Lee, Leok and McClamroch's geometric controller (:mod:`offboard.control.se3`);
* ``cascade``: the PX4-style cascade (:mod:`offboard.control.cascade`).

Every law gets only what the mission says (nominal mass and inertia, gains); the plant's
truth is for the backstepping law's Lyapunov function in simulation only.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from offboard.control.backstepping import BacksteppingController, ControllerParams, PlantTruth
from offboard.control.base import Controller
from offboard.control.cascade import CascadeController, CascadeParams
from offboard.control.se3 import Se3Controller, Se3Params

KINDS = ("backstepping", "nonadaptive", "se3", "cascade")


def make_controller(source: Any, *, kind: str | None = None, baseline: Any = None,
                    truth: PlantTruth | None = None) -> Controller:
    """The controller of ``source``: a mission (its ``controller`` params,
    ``controller_kind`` and ``baseline`` gains) or a bare ``ControllerParams`` (the
    backstepping law, or ``kind``/``baseline`` given here)."""
    if isinstance(source, ControllerParams):
        params = source
    else:
        params = source.controller
        kind = kind or getattr(source, "controller_kind", None)
        baseline = baseline if baseline is not None else getattr(source, "baseline", None)
    kind = kind or ("backstepping" if params.adaptive else "nonadaptive")
    if kind == "backstepping":
        return BacksteppingController(params, truth)
    if kind == "nonadaptive":
        if params.adaptive:
            params = replace(params, adaptive=False)
        return BacksteppingController(params, truth)
    if kind == "se3":
        gains = baseline if isinstance(baseline, Se3Params) else Se3Params(
            j_nominal_kg_m2=params.j_nominal_kg_m2,
            m_nominal_kg=0.5 * (params.m_min_kg + params.m_max_kg))
        return Se3Controller(params, gains)
    if kind == "cascade":
        cg = baseline if isinstance(baseline, CascadeParams) else CascadeParams(
            j_nominal_kg_m2=params.j_nominal_kg_m2,
            m_nominal_kg=0.5 * (params.m_min_kg + params.m_max_kg))
        return CascadeController(params, cg)
    raise ValueError(f"controller kind must be one of {', '.join(KINDS)}, got {kind!r}")
