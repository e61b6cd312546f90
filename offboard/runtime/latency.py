"""The round-trip probe behind ``latency_compensation: auto``.

TIMESYNC requests (``tc1 = 0``, ``ts1`` = our monotonic clock in ns) at 10 Hz while
states flow; an answer (``tc1 != 0`` and ``ts1`` one of our outstanding stamps) is one
round trip. The horizon is the 90th percentile of the last :data:`RTT_WINDOW` round trips
(a late setpoint hurts more than an early one), once there are 5, at most 0.2 s.
"""

from __future__ import annotations

from collections import deque

from offboard.summary import Quantiles

TIMESYNC_PERIOD_S = 0.1
RTT_WINDOW = 50
MAX_HORIZON_S = 0.2


class RttProbe:
    """Outstanding probe stamps, the round trips measured and the auto horizon."""

    def __init__(self) -> None:
        self._out: deque[int] = deque(maxlen=20)  # the oldest unanswered probe is forgotten
        self._window: deque[float] = deque(maxlen=RTT_WINDOW)
        self.rtt_ms = Quantiles()
        self.horizon_s = 0.0
        self.last_probe_s = -1e300

    def due(self, now_s: float) -> bool:
        """Whether a probe is due at monotonic time ``now_s``."""
        return now_s - self.last_probe_s >= TIMESYNC_PERIOD_S

    def sent(self, now_s: float, stamp_ns: int) -> None:
        """A probe stamped ``stamp_ns`` went out at ``now_s``."""
        self._out.append(stamp_ns)
        self.last_probe_s = now_s

    def answer(self, tc1: int, ts1: int, now_ns: int) -> bool:
        """A TIMESYNC arrived; True if it answered one of our probes."""
        if tc1 == 0 or ts1 not in self._out:
            return False
        self._out.remove(ts1)
        rtt = (now_ns - ts1) * 1e-9
        self._window.append(rtt)
        self.rtt_ms.add(rtt * 1e3)
        if len(self._window) >= 5:
            w = sorted(self._window)
            self.horizon_s = min(w[min(len(w) - 1, int(0.9 * len(w)))], MAX_HORIZON_S)
        return True
