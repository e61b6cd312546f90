"""PNG figures of flights (matplotlib, headless Agg backend)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

Cols = dict[str, list[float]]


def _save(fig: plt.Figure, path: str | Path) -> Path:
    p = Path(path)
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def top_view(cols: Cols, path: str | Path, title: str = "Top view (NED: north up, east right)"
             ) -> Path:
    """Actual and desired path seen from above (Fig. 1)."""
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(cols["yd_m"], cols["xd_m"], "k--", lw=1.2, label="desired $p_d$")
    ax.plot(cols["y_m"], cols["x_m"], "C0", lw=1.0, label="actual $p$")
    ax.plot(cols["y_m"][:1], cols["x_m"][:1], "go", label="start")
    ax.set_xlabel("east y (m)")
    ax.set_ylabel("north x (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    ax.set_title(title)
    return _save(fig, path)


def error_norm(series: Sequence[tuple[str, list[float], list[float]]], path: str | Path,
               title: str = r"Position error $\|z_1\|$", log: bool = True,
               events_s: Sequence[float] = (), threshold_m: float | None = 0.1) -> Path:
    """``||z1||`` against time for one or more flights (Figs. 2, 4, 5)."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for label, t, e in series:
        ax.plot(t, e, lw=1.0, label=label)
    for te in events_s:
        ax.axvline(te, color="grey", ls=":", lw=1)
    if threshold_m is not None:
        ax.axhline(threshold_m, color="r", ls="--", lw=0.8, label=f"{threshold_m:g} m")
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$\|z_1\|$ (m)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best")
    ax.set_title(title)
    return _save(fig, path)


def thrust(series: Sequence[tuple[str, list[float], list[float]]],
           bounds: Sequence[tuple[str, float]], path: str | Path,
           title: str = "Thrust T against its bounds") -> Path:
    """``T`` against the paper's bound (28) and the rigorous bound (Fig. 3)."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for label, t, T in series:
        ax.plot(t, T, lw=1.0, label=label)
    styles = ["--", "-.", ":", (0, (5, 1))]
    for i, (label, b) in enumerate(bounds):
        ax.axhline(b, color=f"C{3 + i}", ls=styles[i % len(styles)], lw=1.2,
                   label=f"{label} = {b:.2f} N")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("T (N)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def error_and_mass(t: list[float], err: list[float], m_hat: list[float], m_true: list[float],
                   path: str | Path, title: str, events_s: Sequence[float] = ()) -> Path:
    """``||z1||`` and the mass estimate against the truth (Fig. 5)."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a1.plot(t, err, lw=1.0)
    a1.axhline(0.1, color="r", ls="--", lw=0.8, label="0.1 m")
    a1.set_yscale("log")
    a1.set_ylabel(r"$\|z_1\|$ (m)")
    a1.grid(True, which="both", alpha=0.3)
    a1.legend()
    a2.plot(t, m_hat, lw=1.2, label=r"$\hat m = 1/\hbar(\hat\Delta_1)$")
    a2.plot(t, m_true, "k--", lw=1.0, label="true m")
    a2.set_ylabel("mass (kg)")
    a2.set_xlabel("t (s)")
    a2.grid(True, alpha=0.3)
    a2.legend()
    for te in events_s:
        a1.axvline(te, color="grey", ls=":", lw=1)
        a2.axvline(te, color="grey", ls=":", lw=1)
    a1.set_title(title)
    return _save(fig, path)


def lyapunov(t: list[float], dv: list[float], rhs: list[float], path: str | Path,
             title: str) -> Path:
    """Measured ``dV/dt`` against the right-hand side of (23), and their difference."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a1.plot(t, rhs, "k", lw=2.0, label="right-hand side of (23)")
    a1.plot(t, dv, "C1--", lw=1.0, label="dV/dt, central difference")
    a1.set_ylabel("dV/dt")
    a1.set_yscale("symlog", linthresh=1e-3)
    a1.grid(True, alpha=0.3)
    a1.legend()
    res = [abs(a - b) for a, b in zip(dv, rhs)]
    floor = [max(r, 1e-16) for r in res]
    a2.plot(t, floor, "C3", lw=0.8)
    a2.set_yscale("log")
    a2.set_ylabel("|residual|")
    a2.set_xlabel("t (s)")
    a2.grid(True, which="both", alpha=0.3)
    a1.set_title(title)
    return _save(fig, path)


def estimates(t: list[float], cols: Cols, path: str | Path, truth: Cols | None = None) -> Path:
    """Mass, disturbance and inertia estimates, with the truth where known."""
    fig, axs = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    axs[0].plot(t, cols["m_hat_kg"], label=r"$\hat m$")
    if "m_true_kg" in cols and any(math.isfinite(x) for x in cols["m_true_kg"]):
        axs[0].plot(t, cols["m_true_kg"], "k--", label="true m")
    axs[0].set_ylabel("kg")
    for k in ("b1x_hat_m_s2", "b1y_hat_m_s2", "b1z_hat_m_s2"):
        if k in cols:
            axs[1].plot(t, cols[k], label=k.replace("_hat_m_s2", "") + r" $\hat b_1$")
    axs[1].set_ylabel("m/s$^2$")
    for k in ("j1_hat_kg_m2", "j2_hat_kg_m2"):
        if k in cols:
            axs[2].plot(t, cols[k], label=k.replace("_hat_kg_m2", "") + r" $\hat J$")
    axs[2].set_ylabel("kg m$^2$")
    axs[2].set_xlabel("t (s)")
    if truth:
        for k, ax in (("b_true", axs[1]), ("j_true", axs[2])):
            for i, v in enumerate(truth.get(k, [])):
                ax.axhline(v, color=f"C{i}", ls=":", lw=1)
    for ax in axs:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axs[0].set_title("Estimates")
    return _save(fig, path)


def latency_histogram(latency_ms: list[float], path: str | Path) -> Path:
    """Histogram of tick latency (state received -> setpoint sent)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    xs = sorted(latency_ms)
    p50 = xs[len(xs) // 2]
    p99 = xs[min(len(xs) - 1, int(0.99 * len(xs)))]
    ax.hist(xs, bins=60, color="C0")
    ax.axvline(p50, color="k", ls="--", label=f"p50 {p50:.3f} ms")
    ax.axvline(p99, color="r", ls="--", label=f"p99 {p99:.3f} ms")
    ax.set_yscale("log")
    ax.set_xlabel("tick latency (ms)")
    ax.set_ylabel("ticks")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(f"Tick latency, {len(xs)} ticks")
    return _save(fig, path)
