"""takeoff.vertical_s: the take-off climbs straight up first, then goes across (no sideways
demand while an autopilot may still think it is landed), C4 at every join."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from offboard.config import load_mission
from offboard.mission.plan import build_reference_plan

MISSIONS = Path(__file__).resolve().parent.parent / "configs" / "missions"


def test_vertical_climb_then_across() -> None:
    m = load_mission(MISSIONS / "arducopter_sitl.yaml")
    assert m.takeoff.vertical_s == 4.0
    plan = build_reference_plan(m, (0.3, -0.2, 0.0), 0.0)
    hold, vs = m.takeoff.hold_s, m.takeoff.vertical_s
    assert plan.takeoff_s == vs + m.takeoff.duration_s
    for i in range(41):
        r = plan.update(hold + vs * i / 40)
        assert abs(r.pos_ned_m[0] - 0.3) < 1e-9 and abs(r.pos_ned_m[1] + 0.2) < 1e-9
        assert abs(r.acc_ned_m_s2[0]) < 1e-12 and abs(r.acc_ned_m_s2[1]) < 1e-12
    top = plan.update(hold + vs)
    assert abs(top.pos_ned_m[2] + m.takeoff.vertical_m) < 1e-9
    # C4 across the join: the derivatives match from both sides
    e = 1e-6
    a, b = plan.update(hold + vs - e), plan.update(hold + vs + e)
    for f in ("vel_ned_m_s", "acc_ned_m_s2", "jerk_ned_m_s3"):
        assert all(abs(x - y) < 1e-4 for x, y in zip(getattr(a, f), getattr(b, f))), f
    # and the tracking starts where it did, just later
    m0 = replace(m, takeoff=replace(m.takeoff, vertical_s=0.0))
    p0 = build_reference_plan(m0, (0.3, -0.2, 0.0), 0.0)
    assert plan.t_track_s == p0.t_track_s + vs
    assert plan.update(plan.t_track_s + 3.0).pos_ned_m == p0.update(p0.t_track_s + 3.0).pos_ned_m
