"""The terminal status line and the event lines of a flight (stderr)."""

from __future__ import annotations

import sys
import time
from typing import Any


class StatusLine:
    """At most 10 lines a second on a terminal (redrawn in place), 1 a second otherwise."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self._last = 0.0
        self._rx_prev = 0
        self._tx_prev = 0

    def event(self, t_s: float, text: str) -> None:
        """One event line (phase changes, warnings, safety trips)."""
        if not self.enabled:
            return
        if self.tty:
            sys.stderr.write("\r\033[K")
        print(f"offboard: [{t_s:7.2f} s] {text}", file=sys.stderr, flush=True)

    def update(self, t_s: float, phase_name: str, counters: dict[str, int], status: Any,
               err_m: float, horizon_s: float) -> None:
        """Redraw the line when due: time, phase, |z1|, m_hat, T / T_bound, link rates."""
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < (0.1 if self.tty else 1.0):
            return
        dt_wall = now - self._last if self._last else 1.0
        self._last = now
        rx = counters["rx_msgs"] - self._rx_prev
        tx = counters["tx_msgs"] - self._tx_prev
        self._rx_prev, self._tx_prev = counters["rx_msgs"], counters["tx_msgs"]
        rates = f"rx {rx / dt_wall:5.0f}/s tx {tx / dt_wall:5.0f}/s"
        if status is not None:
            bound = status.thrust_bound_rigorous_n
            line = (f"t {t_s:7.2f} s  {phase_name:9s} |z1| {err_m:6.3f} m  "
                    f"m_hat {status.m_hat_kg:5.3f} kg  T/Tb {status.thrust_n / bound:4.2f}  "
                    + rates)
            if horizon_s > 0.0:
                line += f"  predict {horizon_s * 1e3:3.0f} ms"
        else:
            line = f"t {t_s:7.2f} s  {phase_name:9s} " + rates
        sys.stderr.write(("\r" + line + "\033[K") if self.tty else (line + "\n"))
        sys.stderr.flush()

    def close(self) -> None:
        """End the redrawn line."""
        if self.enabled and self.tty:
            sys.stderr.write("\n")
