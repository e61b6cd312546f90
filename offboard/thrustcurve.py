"""Thrust curves: normalized thrust (0..1, as MAVLink carries it) <-> newtons.

``linear``: ``T = T_max u``. ``quadratic``: ``T = T_max (a u^2 + (1 - a) u)`` with
``a`` in [0, 1] (``a = 1`` is the pure square law of a fixed-pitch rotor,
``T ~ omega^2`` with ``omega ~ u``). Both are monotone on [0, 1], so the
inverse is unique. The companion maps its thrust command through
``to_normalized``; the SITL maps the setpoint back through ``to_newtons``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ThrustCurve:
    """A monotone map from normalized thrust to newtons."""

    thrust_max_n: float
    kind: str = "linear"  # "linear" | "quadratic"
    quad_a: float = 1.0

    def __post_init__(self) -> None:
        if not self.thrust_max_n > 0.0:
            raise ValueError(f"thrust_max_n must be > 0, got {self.thrust_max_n}")
        if self.kind not in ("linear", "quadratic"):
            raise ValueError(f"thrust curve kind must be linear|quadratic, got {self.kind!r}")
        if not 0.0 <= self.quad_a <= 1.0:
            raise ValueError(f"quad_a must be in [0, 1], got {self.quad_a}")

    def to_newtons(self, u: float) -> float:
        """Normalized thrust (clamped to [0, 1]) -> N."""
        u = 0.0 if not u > 0.0 else (1.0 if u > 1.0 else u)
        if self.kind == "linear":
            return self.thrust_max_n * u
        a = self.quad_a
        return self.thrust_max_n * (a * u * u + (1.0 - a) * u)

    def to_normalized(self, thrust_n: float) -> tuple[float, bool]:
        """N -> normalized thrust in [0, 1], and whether it had to be clipped."""
        if not math.isfinite(thrust_n):
            return 0.0, True
        x = thrust_n / self.thrust_max_n
        clipped = False
        if x <= 0.0:
            clipped = x < 0.0
            return 0.0, clipped
        if x > 1.0:
            return 1.0, True
        if self.kind == "linear":
            return x, clipped
        a = self.quad_a
        if a == 0.0:
            return x, clipped
        b = 1.0 - a
        return (-b + math.sqrt(b * b + 4.0 * a * x)) / (2.0 * a), clipped
