"""The adaptive saturated controller for a second-order system, Sec. IV-A.

Plant: ``x'' = lambda u + b`` with ``lambda in [lambda_min, lambda_max]`` and
``|b| <= b_max`` unknown constants. Errors ``z_a = x - x_d``, ``z_b = x' - x_d'``,
``z_c = kappa_a (z_a + zeta z_b)``. Control (6), with ``hbar^-1(x)`` read as
``1 / hbar(x)``, and estimation laws (7), with ``d_hat`` read as ``b_hat``.
Along solutions ``dVb/dt = -W(z_b, z_c)`` (eq. 8).
"""

from __future__ import annotations

from dataclasses import dataclass

from offboard.control.saturation import Projection, Saturation


@dataclass(frozen=True, slots=True)
class SdsStatus:
    """Errors and Lyapunov quantities of one evaluation."""

    z_a: float
    z_b: float
    z_c: float
    W: float
    lambda_hat_proj: float
    b_hat_proj: float


@dataclass(frozen=True, slots=True)
class SdsController:
    """Eqs. (6)-(7). ``alpha``, ``beta`` are the adaptation gains of (7)."""

    kappa_a: float
    kappa_b: float
    zeta: float
    alpha: float
    beta: float
    sigma: Saturation
    proj_lambda: Projection
    proj_b: Projection

    def evaluate(
        self,
        x: float,
        x_dot: float,
        xd: float,
        xd_dot: float,
        xd_ddot: float,
        lambda_hat: float,
        b_hat: float,
    ) -> tuple[float, float, float, SdsStatus]:
        """Return ``(u, lambda_hat_dot, b_hat_dot, status)`` of eqs. (6)-(7)."""
        za = x - xd
        zb = x_dot - xd_dot
        zc = self.kappa_a * (za + self.zeta * zb)
        sc = self.sigma.value(zc)
        e = zb + self.zeta * sc
        se = self.sigma.value(e)
        hl = self.proj_lambda.value(lambda_hat)
        hb = self.proj_b.value(b_hat)
        u = -(hb - xd_ddot + self.kappa_b * se + sc) / hl  # (6)
        w = self.kappa_b * e * se + self.zeta * sc * sc
        status = SdsStatus(za, zb, zc, w, hl, hb)
        return u, self.alpha * e * u, self.beta * e, status  # (7)

    def lyapunov(
        self,
        x: float,
        x_dot: float,
        xd: float,
        xd_dot: float,
        lambda_hat: float,
        b_hat: float,
        lambda_true: float,
        b_true: float,
    ) -> float:
        """``V_b`` of eq. (4), which needs the true parameters."""
        za = x - xd
        zb = x_dot - xd_dot
        zc = self.kappa_a * (za + self.zeta * zb)
        va = 0.5 * zb * zb + self.sigma.integral(zc) / self.kappa_a
        return (
            va
            + self.proj_lambda.lyapunov_term(lambda_hat, lambda_true) / self.alpha
            + self.proj_b.lyapunov_term(b_hat, b_true) / self.beta
        )

    def input_bound(self, a_max: float) -> float:
        """Theorem 1's bound on ``|u|``, made strict by the projection margins.

        ``(b_max + eps_b + a_max + kappa_b sigma_max + sigma_max) / (lambda_min - eps_l)``
        with ``b_max = max(|mu_a|, |mu_b|)`` of the disturbance projection.
        """
        smax = self.sigma.sigma_max
        b_max = max(abs(self.proj_b.lower), abs(self.proj_b.upper))
        lam_min = self.proj_lambda.lower - self.proj_lambda.eps
        return (b_max + self.proj_b.eps + a_max + self.kappa_b * smax + smax) / lam_min
