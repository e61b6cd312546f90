"""Which vehicle states the loop uses: duplicates and late (reordered) states skipped, time
jumps and invalid frames rejected, each rejection counted by kind and said once.

One ODOMETRY stamped 1000 s ahead once moved the plan to its end: a state older than the
last accepted one, or newer by more than ``max(MAX_JUMP_S, 5 x the wall time that
passed)``, is rejected and leaves the clock where it was. Rejected states do not refresh
the state machine's freshness, so a stream of them ends the flight as a stale link, with
the rejections named in the exit reason (:meth:`StateGate.note`).
"""

from __future__ import annotations

from offboard.types import VehicleState

MAX_JUMP_S = 0.25


class StateGate:
    """The last accepted state's times and the counts of what was not accepted."""

    def __init__(self) -> None:
        self.prev_t_s: float | None = None  # vehicle time of the last accepted state
        self.prev_rx_s: float | None = None  # monotonic time it arrived
        self.skipped = 0  # duplicates and late states
        self.rejected: dict[str, int] = {}  # kind -> count
        self.streak = 0  # rejected since the last accepted state
        self.last_reason = ""

    def reject(self, why: str) -> bool:
        """Count one rejected state; True the first time this kind is seen."""
        kind = why.split(":")[0]
        n = self.rejected.get(kind, 0)
        self.rejected[kind] = n + 1
        self.streak += 1
        self.last_reason = why
        return n == 0

    def check(self, st: VehicleState, now_s: float) -> str | None:
        """'duplicate' (or late), a rejection reason, or None when ``st`` is to be used (then it is
        taken as the last accepted state)."""
        if self.prev_t_s is not None and self.prev_rx_s is not None:
            dv = st.t_s - self.prev_t_s
            if -MAX_JUMP_S < dv <= 0.0:  # a duplicate, or late (reordered on the link)
                self.skipped += 1
                return "duplicate"
            if dv < 0.0:
                return f"time went back: {dv:+.3f} s"
            wall = now_s - self.prev_rx_s
            if dv > max(MAX_JUMP_S, 5.0 * wall):
                return (f"time jumped: {dv:+.3f} s on the vehicle clock in {wall:.3f} s of "
                        f"wall time")
        return None

    def accept(self, st: VehicleState, now_s: float) -> float | None:
        """Take ``st`` as the last accepted state; returns the vehicle-time step from the
        previous one (None for the first)."""
        dt = None if self.prev_t_s is None else st.t_s - self.prev_t_s
        self.prev_t_s, self.prev_rx_s = st.t_s, now_s
        self.streak = 0
        return dt

    def note(self) -> str:
        """What to add to an exit reason when the flight ended amid rejected states."""
        if not self.streak:
            return ""
        return f"; the last {self.streak} states were rejected ({self.last_reason})"
