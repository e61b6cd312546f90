"""Saturation ``sigma`` and the projection ``hbar`` of Sec. IV-A.

``sigma(x) = sigma_max tanh(x)`` is the paper's saturation (Sec. V); it meets
``|sigma| <= sigma_max`` and ``x sigma(x) >= 0`` (Sec. II).

``hbar`` is the projection function printed after eq. (4). Remark 1: it is C1
and its range is ``(mu_b - eps, mu_a + eps)``. Vectors are projected
componentwise (Remark 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Saturation:
    """``sigma(x) = sigma_max tanh(x)``, applied elementwise."""

    sigma_max: float

    def __post_init__(self) -> None:
        if not self.sigma_max > 0.0:
            raise ValueError(f"sigma_max must be > 0, got {self.sigma_max}")

    def value(self, x: float) -> float:
        """sigma(x)."""
        return self.sigma_max * math.tanh(x)

    def deriv(self, x: float) -> float:
        """d sigma / dx = sigma_max (1 - tanh(x)^2)."""
        t = math.tanh(x)
        return self.sigma_max * (1.0 - t * t)

    def integral(self, x: float) -> float:
        """int_0^x sigma(s) ds = sigma_max ln cosh(x), overflow-free."""
        ax = abs(x)
        return self.sigma_max * (ax + math.log1p(math.exp(-2.0 * ax)) - math.log(2.0))


@dataclass(frozen=True, slots=True)
class Projection:
    """The paper's projection ``hbar`` with bounds ``[lower, upper]`` and margin ``eps``.

    ``lower`` is the paper's ``mu_b``, ``upper`` its ``mu_a``. Inside the bounds
    hbar is the identity; outside it bends smoothly (C1) and approaches
    ``upper + eps`` or ``lower - eps`` without reaching them.
    """

    lower: float
    upper: float
    eps: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lower) and math.isfinite(self.upper)):
            raise ValueError("projection bounds must be finite")
        if not self.upper > self.lower:
            raise ValueError(f"projection needs upper > lower, got [{self.lower}, {self.upper}]")
        if not self.eps > 0.0:
            raise ValueError(f"projection margin eps must be > 0, got {self.eps}")

    def value(self, mu: float) -> float:
        """hbar(mu)."""
        if mu > self.upper:
            return self.upper + self.eps * (1.0 - math.exp((self.upper - mu) / self.eps))
        if mu < self.lower:
            return self.lower - self.eps * (1.0 - math.exp((mu - self.lower) / self.eps))
        return mu

    def deriv(self, mu: float) -> float:
        """d hbar / d mu: 1 inside the bounds, exponentially decaying outside."""
        if mu > self.upper:
            return math.exp((self.upper - mu) / self.eps)
        if mu < self.lower:
            return math.exp((mu - self.lower) / self.eps)
        return 1.0

    def antiderivative(self, mu: float) -> float:
        """H(mu) with H' = hbar, H continuous, H(mu) = mu^2/2 inside the bounds."""
        a, b, e = self.upper, self.lower, self.eps
        if mu > a:
            return (a + e) * mu + e * e * math.exp((a - mu) / e) - 0.5 * a * a - e * a - e * e
        if mu < b:
            return (b - e) * mu + e * e * math.exp((mu - b) / e) - 0.5 * b * b + e * b - e * e
        return 0.5 * mu * mu

    def lyapunov_term(self, estimate: float, truth: float) -> float:
        """``int_0^{estimate - truth} (hbar(rho + truth) - truth) d rho`` (eq. 4), >= 0.

        Equals ``H(estimate) - H(truth) - truth (estimate - truth)``. For a truth
        inside the bounds (Assumption 1) it is evaluated without that
        cancellation: ``(c - truth)^2 / 2`` up to ``c = clamp(estimate)``, plus
        the closed-form integral over the bent part outside the bounds.
        """
        a, b, e = self.upper, self.lower, self.eps
        if not b <= truth <= a:
            return self.antiderivative(estimate) - self.antiderivative(truth) - truth * (
                estimate - truth
            )
        if estimate > a:
            d = estimate - a
            return 0.5 * (a - truth) ** 2 + (a - truth + e) * d - e * e * -math.expm1(-d / e)
        if estimate < b:
            d = b - estimate
            return 0.5 * (b - truth) ** 2 + (truth - b + e) * d - e * e * -math.expm1(-d / e)
        return 0.5 * (estimate - truth) ** 2
