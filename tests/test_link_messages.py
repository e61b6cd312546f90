"""ATTITUDE_QUATERNION + LOCAL_POSITION_NED -> the vehicle state (autopilots without
ODOMETRY, ArduCopter)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from offboard.link.messages import StatePairer


def _att(t_ms: int, q: tuple = (1.0, 0.0, 0.0, 0.0), rates: tuple = (0.1, -0.2, 0.3)) -> object:
    m = SimpleNamespace(time_boot_ms=t_ms, q1=q[0], q2=q[1], q3=q[2], q4=q[3],
                        rollspeed=rates[0], pitchspeed=rates[1], yawspeed=rates[2])
    m.get_type = lambda: "ATTITUDE_QUATERNION"
    return m


def _pos(t_ms: int, p: tuple = (1.0, 2.0, -3.0), v: tuple = (0.5, 0.0, -0.1)) -> object:
    m = SimpleNamespace(time_boot_ms=t_ms, x=p[0], y=p[1], z=p[2], vx=v[0], vy=v[1], vz=v[2])
    m.get_type = lambda: "LOCAL_POSITION_NED"
    return m


@pytest.mark.parametrize("first", ["att", "pos"])
def test_a_pair_makes_one_state_in_either_order(first: str) -> None:
    sp = StatePairer()
    a, p = _att(1000), _pos(1000)
    msgs = (a, p) if first == "att" else (p, a)
    assert sp.add(msgs[0]) is None
    st = sp.add(msgs[1])
    assert st is not None and st.t_s == pytest.approx(1.0)
    assert st.pos_ned_m == (1.0, 2.0, -3.0) and st.vel_ned_m_s == (0.5, 0.0, -0.1)
    assert st.omega_frd_rad_s == (0.1, -0.2, 0.3) and st.rot_body_to_ned[0] == 1.0
    assert sp.add(_att(1010)) is None  # each message is used once


def test_unmatched_times_wait_for_the_partner() -> None:
    sp = StatePairer()
    assert sp.add(_att(1000)) is None
    assert sp.add(_pos(1020)) is None and sp.skewed == 1  # 20 ms apart: no state
    st = sp.add(_att(1020))
    assert st is not None and st.t_s == pytest.approx(1.02)


def test_non_finite_and_bad_quaternion_are_counted_not_used() -> None:
    sp = StatePairer()
    sp.add(_att(1000))
    assert sp.add(_pos(1000, p=(math.nan, 0.0, 0.0))) is None and sp.invalid == 1
    sp.add(_att(1010, q=(0.0, 0.0, 0.0, 0.0)))
    assert sp.add(_pos(1010)) is None and sp.invalid == 2
