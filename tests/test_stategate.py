"""The state gate: what the loop takes from the vehicle's stream."""

from __future__ import annotations

from offboard.runtime.stategate import StateGate
from offboard.types import VehicleState

R = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _st(t: float) -> VehicleState:
    return VehicleState(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), R, (0.0, 0.0, 0.0))


def test_in_order_states_pass_and_give_their_step() -> None:
    g = StateGate()
    assert g.check(_st(10.0), 0.0) is None and g.accept(_st(10.0), 0.0) is None
    assert g.check(_st(10.004), 0.004) is None and g.accept(_st(10.004), 0.004) == \
        __import__("pytest").approx(0.004)


def test_a_state_far_ahead_is_rejected_and_leaves_the_clock() -> None:
    g = StateGate()
    g.accept(_st(10.0), 0.0)
    why = g.check(_st(1010.0), 0.004)
    assert why is not None and why.startswith("time jumped")
    assert g.reject(why) and not g.reject(why)  # said once, counted twice
    assert g.rejected == {"time jumped": 2} and g.streak == 2
    assert "the last 2 states were rejected (time jumped" in g.note()
    assert g.check(_st(10.004), 0.008) is None  # the real stream goes on
    g.accept(_st(10.004), 0.008)
    assert g.streak == 0 and g.note() == ""


def test_a_long_gap_in_wall_time_is_not_a_jump() -> None:
    g = StateGate()
    g.accept(_st(10.0), 0.0)
    assert g.check(_st(12.0), 2.0) is None  # 2 s of link outage: the vehicle clock went on


def test_late_and_duplicate_are_skipped_a_clock_going_back_is_rejected() -> None:
    g = StateGate()
    g.accept(_st(10.0), 0.0)
    assert g.check(_st(10.0), 0.001) == "duplicate"
    assert g.check(_st(9.996), 0.001) == "duplicate"  # reordered on the link
    assert g.skipped == 2
    why = g.check(_st(3.0), 0.002)
    assert why is not None and why.startswith("time went back")
