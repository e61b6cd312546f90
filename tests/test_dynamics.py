"""sitl/dynamics.py: the plant of eqs. (1)-(2)."""

from __future__ import annotations

import math

import pytest

from offboard.geometry import euler_to_rot, quat_to_rot, rot_to_euler, rot_to_quat
from sitl.dynamics import Event, Plant, PlantParams, make_state, rk4_step

J = (6.5e-4, 7.5e-4, 1.3e-3)


def _ang_mom_inertial(s: tuple[float, ...], j: tuple[float, float, float]) -> list[float]:
    r = s[6:15]
    hb = [j[0] * s[15], j[1] * s[16], j[2] * s[17]]
    return [r[3 * i] * hb[0] + r[3 * i + 1] * hb[1] + r[3 * i + 2] * hb[2] for i in range(3)]


def test_torque_free_rotation_conserves_momentum_and_energy() -> None:
    """The gyroscopic term is exact: R J w and w.J w are invariant without torque."""
    s = make_state(omega_frd_rad_s=(3.0, -2.0, 5.0))
    h0 = _ang_mom_inertial(s, J)
    e0 = sum(j * w * w for j, w in zip(J, s[15:18]))
    for _ in range(5000):
        s = rk4_step(s, 1e-3, 0.0, (0.0, 0.0, 0.0), 0.2, J, (0.0, 0.0, 0.0), 9.8)
    h1 = _ang_mom_inertial(s, J)
    e1 = sum(j * w * w for j, w in zip(J, s[15:18]))
    assert h1 == pytest.approx(h0, rel=1e-6, abs=1e-12)
    assert e1 == pytest.approx(e0, rel=1e-6)


def test_rotation_stays_orthonormal() -> None:
    s = make_state(omega_frd_rad_s=(10.0, 7.0, -4.0))
    for _ in range(20000):
        s = rk4_step(s, 1e-3, 0.0, (1e-4, 0.0, 0.0), 0.2, J, (0.0, 0.0, 0.0), 9.8)
    r = s[6:15]
    for i in range(3):
        for k in range(3):
            dot = sum(r[3 * i + c] * r[3 * k + c] for c in range(3))
            assert dot == pytest.approx(1.0 if i == k else 0.0, abs=1e-12)


def test_free_fall_and_hover_thrust() -> None:
    """v' = -(T/m) R u3 + g u3 + b_v (eq. 2), z down."""
    p = Plant(PlantParams(mass_kg=0.2, b_v_m_s2=(0.0, 0.0, 0.0)))
    for _ in range(1000):
        p.step(0.0, (0.0, 0.0, 0.0), 1e-3)
    assert p.s[2] == pytest.approx(0.5 * 9.8, rel=1e-9)
    h = Plant(PlantParams(mass_kg=0.2, b_v_m_s2=(0.1, 0.2, 0.3)))
    for _ in range(1000):
        h.step(0.2 * (9.8 + 0.3), (0.0, 0.0, 0.0), 1e-3)
    assert h.s[2] == pytest.approx(0.0, abs=1e-12)
    assert h.s[0] == pytest.approx(0.5 * 0.1, rel=1e-9)  # the horizontal disturbance acts


def test_rk4_is_fourth_order() -> None:
    def run(dt: float) -> float:
        s = make_state(rot_body_to_ned=euler_to_rot(0.3, -0.2, 0.1), omega_frd_rad_s=(1, -2, 0.5))
        for _ in range(int(round(1.0 / dt))):
            s = rk4_step(s, dt, 2.5, (1e-4, -2e-4, 0.0), 0.2, J, (0.1, 0.2, 0.3), 9.8)
        return s[0]

    ref = run(1e-4)
    e1, e2 = abs(run(0.02) - ref), abs(run(0.01) - ref)
    assert e1 / e2 > 10.0  # 16 for a 4th-order method


def test_events_change_mass_at_their_time() -> None:
    ev = (Event(0.5, "mass", 0.3), Event(0.7, "disturbance", (1.0, 0.0, 0.0)),
          Event(0.2, "gust", (0.0, 2.0, 0.0), 0.1), Event(0.9, "inertia", (1e-3, 1e-3, 2e-3)))
    p = Plant(PlantParams(mass_kg=0.2, events=ev))
    seen = {}
    for _ in range(1000):
        p.step(1.0, (0.0, 0.0, 0.0), 1e-3)
        seen[round(p.t_s, 3)] = (p.mass_kg, p.disturbance(), p.j_kg_m2)
    assert seen[0.5][0] == 0.2 and seen[0.501][0] == 0.3
    assert seen[0.25][1][1] == pytest.approx(2.2) and seen[0.35][1][1] == pytest.approx(0.2)
    assert seen[0.75][1] == (1.0, 0.0, 0.0)
    assert seen[0.95][2] == (1e-3, 1e-3, 2e-3)


def test_motor_lag_first_order() -> None:
    tau = 0.02
    p = Plant(PlantParams(motor_tau_s=tau))
    for _ in range(20):
        p.step(1.0, (0.0, 0.0, 0.0), 1e-3)
    assert p.thrust_act_n == pytest.approx(1.0 - math.exp(-1.0), rel=1e-9)


def test_ground_holds_until_thrust_exceeds_weight() -> None:
    p = Plant(PlantParams(mass_kg=0.2, b_v_m_s2=(0.0, 0.0, 0.0), ground=True))
    for _ in range(500):
        p.step(0.9 * 0.2 * 9.8, (0.0, 0.0, 0.0), 1e-3)
    assert p.on_ground and p.s[2] == 0.0
    for _ in range(500):
        p.step(1.2 * 0.2 * 9.8, (0.0, 0.0, 0.0), 1e-3)
    assert not p.on_ground and p.s[2] < -0.1
    for _ in range(3000):
        p.step(0.0, (0.0, 0.0, 0.0), 1e-3)
    assert p.on_ground and p.s[2] == 0.0 and p.s[5] == 0.0


def test_thrust_limits_clip_and_count() -> None:
    p = Plant(PlantParams(thrust_max_n=1.0, thrust_min_n=0.0))
    p.step(5.0, (0.0, 0.0, 0.0), 1e-3)
    p.step(-1.0, (0.0, 0.0, 0.0), 1e-3)
    assert p.thrust_clips == 2


def test_geometry_roundtrips() -> None:
    for e in ((0.1, -0.2, 0.3), (1.0, 0.5, -2.5), (-0.7, 1.2, 3.0)):
        r = euler_to_rot(*e)
        assert rot_to_euler(r) == pytest.approx(e, abs=1e-12)
        assert quat_to_rot(rot_to_quat(r)) == pytest.approx(r, abs=1e-12)
