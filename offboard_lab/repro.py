"""``offboard repro``: the paper's Sec. V, reproduced offline, with a report.

Scenarios (configs in ``configs/``): case i and case ii (two speed sets), the
cargo flight with the adaptive law, and the same flight with the non-adaptive
comparison law (adaptation off, estimates fixed at the nominal truth; it
stands in for the paper's [10]). A continuous-time flight checks Theorem 2's
identity ``dV/dt = (23)``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from offboard.cli import configs_dir
from offboard.config import load_mission
from offboard.log import write_csv, write_json
from offboard.summary import mass_phases
from offboard_lab import plots
from sitl.offline import FlightRecord, lyapunov_residual, simulate, simulate_continuous
from sitl.plantconfig import load_plant

CONFIG_DIR = configs_dir()

SCENARIOS = {
    "case_i": ("missions/paper_case_i.yaml", "plants/paper.yaml"),
    "case_ii": ("missions/paper_case_ii.yaml", "plants/paper.yaml"),
    "cargo_adaptive": ("missions/paper_cargo.yaml", "plants/paper_cargo.yaml"),
    "cargo_baseline": ("missions/paper_cargo_baseline.yaml", "plants/paper_cargo.yaml"),
}
PAPER_BOUND_CASE_I_N = 5.04
PAPER_BOUND_CASE_II_N = 5.16


def run(out_dir: str | Path, lyapunov_s: float = 8.0, lyapunov_dt_s: float = 2e-4,
        log_every: int = 10) -> dict[str, Any]:
    """Fly every scenario, write figures, ``summary.json`` and ``REPORT.md``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    recs: dict[str, FlightRecord] = {}
    summary: dict[str, Any] = {}
    for name, (mfile, pfile) in SCENARIOS.items():
        mission = load_mission(CONFIG_DIR / mfile)
        plant = load_plant(CONFIG_DIR / pfile)
        rec = simulate(mission, plant)
        recs[name] = rec
        s = dict(rec.summary)
        s["mission"] = mfile
        s["plant"] = pfile
        if name.startswith("cargo"):
            edges = [0.0] + [ev.t_s for ev in plant.params.events] + [mission.duration_s + 1e-9]
            cols = rec.columns
            s["phases"] = mass_phases(cols["t_s"], cols["err_m"], cols["m_hat_kg"],
                                      cols["m_true_kg"], edges)
        summary[name] = s
        write_csv(out / f"{name}.csv", rec.columns, every=log_every)

    # Theorem 2: dV/dt = (23) along the continuous-time closed loop of case i.
    m1 = load_mission(CONFIG_DIR / SCENARIOS["case_i"][0])
    p1 = load_plant(CONFIG_DIR / SCENARIOS["case_i"][1])
    lyap = lyapunov_residual(simulate_continuous(m1, p1, lyapunov_s, lyapunov_dt_s))
    summary["lyapunov_residual_max"] = lyap["residual_max"]
    summary["lyapunov_rhs_max"] = lyap["rhs_max"]
    summary["lyapunov_relative"] = lyap["relative"]
    summary["lyapunov_window_s"] = lyapunov_s
    summary["lyapunov_dt_s"] = lyapunov_dt_s
    summary["choices"] = {
        "delta": m1.controller.delta,
        "delta_note": "the paper does not state delta; 0.05 is our choice",
        "output": "torque", "controller_rate_hz": m1.rate_hz,
        "start": "at rest, level, at the origin",
        "projection_margins": {"eps_delta": m1.controller.eps_delta,
                               "eps_b": m1.controller.eps_b,
                               "eps_beta_frac": m1.controller.eps_beta_frac},
        "inertia_bounds": "0.3x to 3x nominal J1, J2",
    }

    c = {k: r.columns for k, r in recs.items()}
    figs = {
        "fig1_top_view.png": plots.top_view(c["case_i"], out / "fig1_top_view.png",
                                            "Fig. 1: top view, case i (wx, wy) = (0.3, 0.2)"),
        "fig2_error.png": plots.error_norm(
            [("case i (0.3, 0.2)", c["case_i"]["t_s"], c["case_i"]["err_m"]),
             ("case ii (0.9, 0.6)", c["case_ii"]["t_s"], c["case_ii"]["err_m"])],
            out / "fig2_error.png", r"Fig. 2: $\|z_1\|$ for both speed sets"),
        "fig3_thrust.png": plots.thrust(
            [("T case i", c["case_i"]["t_s"], c["case_i"]["thrust_n"]),
             ("T case ii", c["case_ii"]["t_s"], c["case_ii"]["thrust_n"])],
            [("(28) case i", summary["case_i"]["thrust_bound_paper_n"]),
             ("(28) case ii", summary["case_ii"]["thrust_bound_paper_n"]),
             ("rigorous case i", summary["case_i"]["thrust_bound_rigorous_n"]),
             ("rigorous case ii", summary["case_ii"]["thrust_bound_rigorous_n"])],
            out / "fig3_thrust.png", "Fig. 3: thrust against (28) and the rigorous bound"),
        "fig4_cargo_baseline.png": plots.error_norm(
            [("non-adaptive, m known as 0.2 kg", c["cargo_baseline"]["t_s"],
              c["cargo_baseline"]["err_m"])],
            out / "fig4_cargo_baseline.png",
            r"Fig. 4: non-adaptive law, mass 0.2 $\to$ 0.25 $\to$ 0.30 kg",
            events_s=(20.0, 40.0)),
        "fig5_cargo_adaptive.png": plots.error_and_mass(
            c["cargo_adaptive"]["t_s"], c["cargo_adaptive"]["err_m"],
            c["cargo_adaptive"]["m_hat_kg"], c["cargo_adaptive"]["m_true_kg"],
            out / "fig5_cargo_adaptive.png",
            r"Fig. 5: adaptive law, mass 0.2 $\to$ 0.25 $\to$ 0.30 kg", events_s=(20.0, 40.0)),
        "fig6_lyapunov.png": plots.lyapunov(
            lyap["t"], lyap["dV"], lyap["rhs"], out / "fig6_lyapunov.png",
            f"Lyapunov check, case i, continuous time: max residual "
            f"{lyap['residual_max']:.2e} of max |(23)| {lyap['rhs_max']:.1f}"),
    }
    summary["figures"] = sorted(figs)
    write_json(out / "summary.json", summary)
    (out / "REPORT.md").write_text(report(summary))
    return summary


def _fmt(x: Any, nd: int = 4) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, float):
        return f"{x:.{nd}g}" if math.isfinite(x) else str(x)
    return str(x)


def report(s: dict[str, Any]) -> str:
    """REPORT.md: each figure and number beside the paper's claim."""
    ci, cii, ca, cb = s["case_i"], s["case_ii"], s["cargo_adaptive"], s["cargo_baseline"]
    pa = ca.get("phases", [])
    pb = cb.get("phases", [])
    adaptive_ok = all(p["max_err_m"] < 0.1 for p in pa[1:])
    after_first = [p["max_err_m"] for p in pa[1:]]
    base_diverges = bool(pb) and pb[-1]["end_mean_err_m"] > 1.0 and pb[1]["end_mean_err_m"] < 0.5
    rel = s["lyapunov_relative"]

    def yes(ok: bool) -> str:
        return "reproduces" if ok else "**does not reproduce**"

    lines = [
        "# Reproduction of Sec. V",
        "",
        "Produced by `offboard repro`. Paper parameters: k1 = 5, k2 = 3, k3 = 4, zeta = 0.5, "
        "gamma1 = 0.8, gamma2 = 0.01, Lambda1 = Lambda2 = 0.01 I, Gamma_beta = 0.01 I, "
        "m = 0.2 kg, J = diag(6.5, 6.5, 13)e-4 kg m^2, b_v = [0.1, 0.2, 0.3] m/s^2, "
        "sigma = 1.5 tanh, g = 9.8, m_hat(0) = 0.15 kg, m in [0.1, 0.3] kg, bbar = 1.",
        "",
        f"Our choices: delta = {s['choices']['delta']} (**the paper does not state delta**), "
        "torque output, controller at 1 kHz with zero-order hold, RK4 physics at 1 kHz, "
        "start at rest, level, at the origin; projection margins "
        f"{s['choices']['projection_margins']}; {s['choices']['inertia_bounds']}. "
        "The printed equations are corrected as in `docs/controller.md` "
        "(notably the sign of (21)).",
        "",
        "| claim (paper) | ours | verdict |",
        "|---|---|---|",
        f"| Case i: steady error of a few cm (Fig. 2) | mean {_fmt(ci['ss_mean_err_m'])} m, "
        f"max {_fmt(ci['ss_max_err_m'])} m over the last 10 s; converged (< 0.1 m) after "
        f"{_fmt(ci['t_conv_s'])} s | {yes(ci['ss_max_err_m'] < 0.06)} |",
        f"| Case i: (28) = {PAPER_BOUND_CASE_I_N} N | (28) = {ci['thrust_bound_paper_n']:.3f} N "
        f"| {yes(round(ci['thrust_bound_paper_n'], 2) == PAPER_BOUND_CASE_I_N)} |",
        f"| Case i: T never exceeds (28) (Fig. 3) | max T = {ci['max_thrust_n']:.3f} N "
        f"(min {ci['min_thrust_n']:.3f} N) | {yes(ci['thrust_within_paper_bound'])} |",
        f"| Case ii: almost the same steady error as case i | mean "
        f"{_fmt(cii['ss_mean_err_m'])} m, max {_fmt(cii['ss_max_err_m'])} m "
        f"| {yes(abs(cii['ss_mean_err_m'] - ci['ss_mean_err_m']) < 0.01)} |",
        f"| Case ii: (28) = {PAPER_BOUND_CASE_II_N} N | (28) = "
        f"{cii['thrust_bound_paper_n']:.3f} N with the infinity norm; no norm we tried gives "
        f"5.16 | {yes(round(cii['thrust_bound_paper_n'], 2) == PAPER_BOUND_CASE_II_N)} |",
        f"| Case ii: T never exceeds (28) | max T = {cii['max_thrust_n']:.3f} N "
        f"| {yes(cii['thrust_within_paper_bound'])} |",
        f"| Rigorous bound (docs/controller.md) holds "
        f"| case i {ci['thrust_bound_rigorous_n']:.3f} N, "
        f"case ii {cii['thrust_bound_rigorous_n']:.3f} N "
        f"| {yes(ci['thrust_within_rigorous_bound'] and cii['thrust_within_rigorous_bound'])} |",
        "| Cargo, adaptive: stable through 0.2 -> 0.25 -> 0.30 kg, m_hat follows (Fig. 5) | "
        "peak error after each step: " + ", ".join(f"{x:.4f} m" for x in after_first)
        + "; m_hat at the end of each phase: "
        + ", ".join(f"{p['m_hat_end_kg']:.4f} (true {p['m_true_kg']:.2f})" for p in pa)
        + f" kg | {yes(adaptive_ok)} |",
        "| Cargo, non-adaptive [10]: diverges once the mass reaches 0.30 kg (Fig. 4) | "
        "end-of-phase mean error: "
        + ", ".join(f"{p['end_mean_err_m']:.3f} m (m = {p['m_true_kg']:.2f})" for p in pb)
        + f"; final {cb['ss_max_err_m']:.2f} m | {yes(base_diverges)} |",
        f"| Theorem 2: dV/dt = (23) | max residual {s['lyapunov_residual_max']:.3g} against "
        f"max abs (23) = {s['lyapunov_rhs_max']:.3g} (relative {rel:.2e}), continuous-time "
        f"loop, first {s['lyapunov_window_s']:g} s of case i | {yes(rel <= 1e-3)} |",
        "",
        "## Figures",
        "",
        "| figure | file |",
        "|---|---|",
        "| Fig. 1, top view, case i | ![](fig1_top_view.png) |",
        "| Fig. 2, error norm, both speed sets | ![](fig2_error.png) |",
        "| Fig. 3, thrust against (28) and the rigorous bound | ![](fig3_thrust.png) |",
        "| Fig. 4, non-adaptive law under the mass steps | ![](fig4_cargo_baseline.png) |",
        "| Fig. 5, adaptive law: error and m_hat | ![](fig5_cargo_adaptive.png) |",
        "| Lyapunov identity check | ![](fig6_lyapunov.png) |",
        "",
        "## Notes",
        "",
        f"- The steady error is set by delta: the hover offset formula of docs/controller.md gives "
        f"{ci['steady_offset_formula_m']:.4f} m for delta = {ci['delta']}; case i settles at "
        f"{ci['ss_mean_err_m']:.4f} m.",
        "- m_hat settles slightly above the true mass: it absorbs the vertical disturbance "
        "(b_z = 0.3 m/s^2) while b1_hat adapts slowly (Lambda1 = 0.01), as docs/controller.md "
        "predicts "
        "(m (g + b_z) / (g + b1_hat_z)).",
        "- In the last cargo phase the true mass equals m_max, so the projection is active; it "
        "bounds hbar(Delta1_hat), not the raw state.",
        "- The rigorous bound is checked before every flight by `offboard check`; (28) as printed "
        "is not a bound in general (a start far from the path with m_hat(0) = m_max exceeds it).",
        "",
    ]
    return "\n".join(lines)
