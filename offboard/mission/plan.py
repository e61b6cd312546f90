"""The reference of a whole flight: hold at the start, C4 takeoff, the trajectory, C4
descent, rest; on the vehicle's clock, built from where the vehicle stands."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from offboard.trajectory import Hover, Sequence, Trajectory, Transition, from_config
from offboard.types import Reference, Vec3

if TYPE_CHECKING:
    from offboard.config import Mission

GROUND_OFFSET_M = 0.05
"""The start and touchdown references sit this far *below* the ground point (NED +z), so
that on the ground the controller presses the vehicle down instead of hovering it at the
height where it stands: no hop at arming, and a firm touchdown."""


def _rest(p: Vec3, yaw: float = 0.0) -> Reference:
    return Reference(0.0, p, yaw_rad=yaw)


@dataclass(frozen=True)
class ReferencePlan:
    """Hold at the start, C4 takeoff, the trajectory, C4 descent, rest: one C4 reference.

    Times are on the vehicle's clock. Before ``t0_s`` (and always while ``t0_s`` is
    inf, i.e. not scheduled yet) it is the start rest state. Boundaries:
    ``t0_s`` hold begins, ``t_takeoff_s`` the takeoff transition begins,
    ``t_track_s`` the trajectory (at its own t = 0), ``t_descend_s`` the landing
    transition, ``t_end_s`` the rest at ``end.pos_ned_m`` (held from then on).
    """

    name: str
    ground_ned_m: Vec3
    start: Reference
    end: Reference
    t0_s: float
    hold_s: float
    takeoff_s: float
    track_s: float
    landing_s: float
    sequence: Sequence = field(repr=False)
    duration_s: float | None = None  # Trajectory protocol: t_end_s

    @property
    def t_takeoff_s(self) -> float:
        return self.t0_s + self.hold_s

    @property
    def t_track_s(self) -> float:
        return self.t0_s + self.hold_s + self.takeoff_s

    @property
    def t_descend_s(self) -> float:
        return self.t_track_s + self.track_s

    @property
    def t_end_s(self) -> float:
        return self.t_descend_s + self.landing_s

    @property
    def scheduled(self) -> bool:
        return math.isfinite(self.t0_s)

    def at(self, t0_s: float) -> ReferencePlan:
        """The same plan starting its hold at ``t0_s``."""
        return replace(self, t0_s=t0_s, duration_s=t0_s + self.hold_s + self.takeoff_s
                       + self.track_s + self.landing_s)

    def update(self, t_s: float) -> Reference:
        """Reference at vehicle time ``t_s``."""
        tau = t_s - self.t0_s
        if not tau > 0.0:
            return self.start._replace(t_s=t_s)
        return self.sequence.update(tau)._replace(t_s=t_s)

    def phase_at(self, t_s: float) -> str:
        """'hold_start' | 'takeoff' | 'track' | 'descend' | 'done' at vehicle time ``t_s``."""
        if not t_s >= self.t0_s:
            return "hold_start"
        if t_s < self.t_track_s:
            return "takeoff"
        if t_s < self.t_descend_s:
            return "track"
        if t_s < self.t_end_s:
            return "descend"
        return "done"


def build_reference_plan(mission: Mission, start_pos_ned_m: Vec3, t0_s: float = math.inf, *,
                         start_yaw_rad: float | None = None,
                         ground_offset_m: float = GROUND_OFFSET_M,
                         start_ned_m: Vec3 | None = None,
                         hold_s: float | None = None) -> ReferencePlan:
    """The whole reference of a flight from where the vehicle stands.

    Rest at the start point (``start_pos_ned_m`` moved ``ground_offset_m`` down) for
    ``takeoff.hold_s`` from ``t0_s``; a :class:`~offboard.trajectory.Transition` over
    ``takeoff.duration_s`` to the trajectory's full state (position to snap) at its
    t = 0; the trajectory for ``duration_s``; a Transition over ``landing.duration_s``
    from its state at ``duration_s`` to rest ``landing.descend_to_m`` above the start
    ground point (or, with ``landing.autopilot_land: false``, to the start point again,
    just below the ground). C4 everywhere. ``start_yaw_rad`` defaults to the
    trajectory's yaw at t = 0. ``t0_s = inf`` leaves the plan unscheduled (the start
    rest state at every time); schedule it with :meth:`ReferencePlan.at`.
    ``start_ned_m`` and ``hold_s`` override where the takeoff transition starts and the
    hold before it (a takeoff re-anchored at a late lift-off starts from the state there).
    """
    traj = from_config(mission.trajectory)
    gx, gy, gz = (float(c) for c in start_pos_ned_m)
    r0 = traj.update(0.0)
    yaw0 = r0.yaw_rad if start_yaw_rad is None else float(start_yaw_rad)
    start = _rest(start_ned_m if start_ned_m is not None else (gx, gy, gz + ground_offset_m),
                  yaw0)
    r1 = traj.update(mission.duration_s)
    if mission.landing.autopilot_land:
        end_p = (gx, gy, gz - mission.landing.descend_to_m)
    else:
        end_p = (gx, gy, gz + ground_offset_m)
    end = _rest(end_p, r1.yaw_rad)
    hold = mission.takeoff.hold_s if hold_s is None else hold_s
    up, down = mission.takeoff.duration_s, mission.landing.duration_s
    vs = mission.takeoff.vertical_s
    segs: list[tuple[float, Trajectory]] = []
    if hold > 0.0:
        segs.append((0.0, Hover(start.pos_ned_m, yaw0)))
    first = start
    if vs > 0.0:  # straight up first, then across
        sx, sy, _ = start.pos_ned_m
        first = _rest((sx, sy, gz - mission.takeoff.vertical_m), yaw0)
        segs.append((hold, Transition(start, first, 0.0, vs)))
    segs.append((hold + vs, Transition(first, r0._replace(t_s=0.0), 0.0, up)))
    up += vs
    segs.append((hold + up, traj))
    segs.append((hold + up + mission.duration_s, Transition(r1, end, 0.0, down)))
    seq = Sequence(segs)
    plan = ReferencePlan(
        name=f"plan({traj.name})", ground_ned_m=(gx, gy, gz), start=start, end=end,
        t0_s=math.inf, hold_s=hold, takeoff_s=up, track_s=mission.duration_s,
        landing_s=down, sequence=seq, duration_s=math.inf,
    )
    return plan.at(t0_s) if math.isfinite(t0_s) else plan
