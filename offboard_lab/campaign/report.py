"""``REPORT.md`` and the figures of a campaign, from its ``results.csv`` rows.

Per controller: the success rate (outcome ``completed``: flown as planned, by the one
verdict of :mod:`offboard.summary`) and the percentiles p50 / p90 / p99 of the steady mean
error over the runs that ran their plan to the end; the error distribution per controller;
the success rate against each varied parameter; and the worst runs' trajectories, re-flown
(every run is deterministic) rather than stored for all runs.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from offboard_lab import plots
from offboard_lab.campaign.runner import fly, is_number
from offboard_lab.campaign.spec import Campaign, Run

ERR = "ss_mean_err_m"
RAN = ("completed", "not_flown")  # ran the plan to its end: their errors are comparable


def _ran(r: dict[str, Any]) -> bool:
    return r.get("outcome") in RAN and is_number(r.get(ERR))
_RANK = {"diverged": 0, "failed": 1, "not_flown": 2, "completed": 3}


def percentiles(xs: Sequence[Any], qs: Sequence[float] = (50, 90, 99)) -> list[float | None]:
    """Linear-interpolated percentiles of the finite values (None without any)."""
    v = [x for x in xs if is_number(x)]
    if not v:
        return [None] * len(qs)
    return [float(q) for q in np.percentile(np.asarray(v, dtype=float), list(qs))]


def by_controller(rows: list[dict[str, Any]], controllers: Sequence[str],
                  vehicle: str | None = None) -> list[dict[str, Any]]:
    """The table's numbers, one dict per controller (on one vehicle, or all)."""
    out = []
    for k in controllers:
        rs = [r for r in rows if r.get("controller") == k
              and (vehicle is None or r.get("vehicle") == vehicle)]
        n = len(rs)
        count = {o: sum(r.get("outcome") == o for r in rs) for o in
                 ("completed", "not_flown", "diverged", "failed", "invalid", "error")}
        p50, p90, p99 = percentiles([r[ERR] for r in rs if _ran(r)])
        over = sum(r.get("thrust_within_rigorous_bound") is False and
                   is_number(r.get("max_thrust_n")) for r in rs)
        m_err = [abs(r["m_hat_rel_err"]) for r in rs if _ran(r) and is_number(
            r.get("m_hat_rel_err"))]
        out.append({"controller": k if vehicle is None else f"{vehicle} / {k}", "runs": n,
                    **count,
                    "success": count["completed"] / n if n else None,
                    "err_p50": p50, "err_p90": p90, "err_p99": p99,
                    "refused_preflight": sum(r.get("preflight") == "refuse" for r in rs),
                    "thrust_over_rigorous": over,
                    "m_hat_abs_rel_err_p50": percentiles(m_err, (50,))[0]})
    return out


def _f(x: Any, fmt: str = ".4f") -> str:
    return "-" if not is_number(x) else format(x, fmt)


def _pct(x: Any) -> str:
    return "-" if not is_number(x) else f"{100 * x:.1f} %"


def worst_runs(rows: list[dict[str, Any]], n: int) -> list[dict[str, Any]]:
    """The ``n`` worst flown runs: diverged first (the earliest first), then failed, not
    flown, completed (the largest steady mean error first)."""
    flown = [r for r in rows if r.get("outcome") in _RANK]

    def key(r: dict[str, Any]) -> tuple[int, float]:
        if r["outcome"] == "diverged":
            t: Any = r.get("flown_s")
            return 0, float(t) if is_number(t) else 0.0
        e: Any = r.get(ERR)
        return _RANK[str(r["outcome"])], -(float(e) if is_number(e) else math.inf)

    return sorted(flown, key=key)[:n]


def _axis(rows: list[dict[str, Any]], name: str) -> list[Any]:
    """The plotted value of parameter ``name`` per row: a list (JSON text) by its first
    element."""
    out = []
    for r in rows:
        v = r.get(name)
        if isinstance(v, str) and v.startswith("["):
            try:
                first = json.loads(v)[0]
                v = first if not isinstance(first, list) else None
            except (ValueError, IndexError):
                v = None
        out.append(v)
    return out


def success_plot(rows: list[dict[str, Any]], c: Campaign, path: Path) -> Path | None:
    """Success rate against each varied parameter, a line (or bars) per controller."""
    params = c.parameters
    if not params:
        return None
    fig, axs = plots.plt.subplots(len(params), 1, figsize=(8, 3.2 * len(params)), squeeze=False)
    for ax, p in zip(axs[:, 0], params):
        xs = _axis(rows, p.name)
        numeric = all(is_number(x) for x in xs if x is not None) and any(
            x is not None for x in xs)
        for j, k in enumerate(c.controllers):
            pts = [(x, r.get("outcome") == "completed") for x, r in zip(xs, rows)
                   if r.get("controller") == k and x is not None]
            if not pts:
                continue
            if numeric:
                vals = sorted({float(x) for x, _ in pts})
                if len(vals) > 12:  # a draw: 10 bins of equal count
                    edges = list(np.quantile([float(x) for x, _ in pts], np.linspace(0, 1, 11)))
                    centers, rates = [], []
                    for a, b in zip(edges[:-1], edges[1:]):
                        sel = [ok for x, ok in pts if a <= float(x) <= b]
                        if sel:
                            centers.append(0.5 * (a + b))
                            rates.append(sum(sel) / len(sel))
                else:
                    centers = vals
                    rates = [sum(ok for x, ok in pts if float(x) == v) /
                             max(1, sum(1 for x, _ in pts if float(x) == v)) for v in vals]
                ax.plot(centers, [100 * r for r in rates], "o-", label=k)
            else:
                cats = sorted({str(x) for x, _ in pts})
                rates = [sum(ok for x, ok in pts if str(x) == v) /
                         max(1, sum(1 for x, _ in pts if str(x) == v)) for v in cats]
                w = 0.8 / len(c.controllers)
                ax.bar([i + j * w for i in range(len(cats))], [100 * r for r in rates],
                       width=w, label=k)
                ax.set_xticks([i + 0.4 - w / 2 for i in range(len(cats))], cats)
        label = p.name + (" (factor of the base)" if p.kind == "scale" else "")
        if len(p.keys) > 1:
            label += f" (first of {len(p.keys)} keys)"
        ax.set_xlabel(label)
        ax.set_ylabel("success (%)")
        ax.set_ylim(-5, 105)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axs[0, 0].set_title("Success (flown as planned) against each varied parameter")
    return plots._save(fig, path)


def error_plot(rows: list[dict[str, Any]], controllers: Sequence[str], path: Path) -> Path:
    """The distribution (empirical CDF) of the steady mean error per controller."""
    fig, ax = plots.plt.subplots(figsize=(8, 4))
    for k in controllers:
        e = sorted(r[ERR] for r in rows if r.get("controller") == k and _ran(r) and r[ERR] > 0)
        if e:
            ax.step(e, [100 * (i + 1) / len(e) for i in range(len(e))], where="post",
                    label=f"{k} ({len(e)} runs)")
    ax.axvline(0.1, color="r", ls="--", lw=0.8, label="0.1 m")
    ax.set_xscale("log")
    ax.set_xlabel(r"steady mean error $\|z_1\|$, last 10 s (m)")
    ax.set_ylabel("runs at or below (%)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Error distribution per controller (runs that ran their plan to the end)")
    return plots._save(fig, path)


def write_report(c: Campaign, out: Path, rows: list[dict[str, Any]], runs: dict[str, Run], *,
                 link: bool, worst: int | None = None, wall_s: float | None = None,
                 engine: str = "local") -> Path:
    """Write ``REPORT.md`` and the figures into ``out``; returns the report's path."""
    table = by_controller(rows, c.controllers)
    if len(c.vehicles) > 1:
        table += [t for v in c.vehicles for t in by_controller(rows, c.controllers, v.name)]
    figs: list[Path] = [error_plot(rows, c.controllers, out / "errors.png")]
    sp = success_plot(rows, c, out / "success.png")
    if sp is not None:
        figs.append(sp)
    nw = c.worst if worst is None else worst
    bad = worst_runs(rows, nw)
    series = []
    for i, r in enumerate(bad):
        run = runs.get(str(r["run_id"]))
        if run is None:
            continue
        _, cols = fly(c, run, link=link)
        if not cols:
            continue
        series.append((str(r["run_id"]), cols["t_s"], [max(e, 1e-6) for e in cols["err_m"]]))
        figs.append(plots.top_view(cols, out / f"worst_{i + 1}_top.png",
                                   title=f"Worst run {i + 1}: {r['run_id']} ({r['outcome']})"))
    if series:
        figs.insert(1, plots.error_norm(series, out / "worst_errors.png",
                                        title=f"The {len(series)} worst runs, re-flown"))
    lines = [f"# Campaign {c.name}", ""]
    if c.description:
        lines += [c.description, ""]
    total = c.n_runs()
    lines += [
        f"- campaign `{c.file}` (hash `{c.hash}`); "
        + "; ".join(f"{'vehicle ' + v.name + ': ' if len(c.vehicles) > 1 else ''}mission "
                    f"`{v.mission_file}`, plant `{v.plant_file}`" for v in c.vehicles),
        f"- {len(rows)} of {total} runs" + (" (partial: re-run the same command to resume)"
                                            if len(rows) < total else "")
        + f"; {'through the MAVLink SITL in lockstep' if link else 'offline'}, engine {engine}"
        + (f", {wall_s:.1f} s of wall time this session" if wall_s is not None else ""),
        f"- controllers {', '.join(c.controllers)}; {c.seeds} seed(s) from {c.seed_base}",
        "- varied: " + (", ".join(f"`{p.name}` ({p.kind} {_args(p.args)})"
                                  for p in c.parameters) or "nothing"),
        "",
        "## Per controller", "",
        "Success: flown as planned (`completed`, the verdict of `offboard.summary`). Errors: "
        "the steady mean error (last 10 s of tracking) over the runs that ran their plan to "
        "the end (completed or not flown; a diverged run is counted, not averaged).", "",
        "| controller | runs | success | not flown | diverged | failed/invalid/error | "
        "err p50 (m) | err p90 (m) | err p99 (m) | preflight refused | T over rigorous | "
        "abs m_hat err p50 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for t in table:
        lines.append(
            f"| {t['controller']} | {t['runs']} | {_pct(t['success'])} | {t['not_flown']} | "
            f"{t['diverged']} | {t['failed']}/{t['invalid']}/{t['error']} | "
            f"{_f(t['err_p50'])} | {_f(t['err_p90'])} | {_f(t['err_p99'])} | "
            f"{t['refused_preflight']} | {t['thrust_over_rigorous']} | "
            f"{_pct(t['m_hat_abs_rel_err_p50'])} |")
    lines += _grid_tables(rows, c)
    lines += ["", "## Worst runs", ""]
    if bad:
        lines += ["| run | outcome | steady mean err (m) | peak T (N) | reason |",
                  "|---|---|---|---|---|"]
        for r in bad:
            lines.append(f"| {r['run_id']} | {r['outcome']} | {_f(r.get(ERR))} | "
                         f"{_f(r.get('max_thrust_n'), '.3f')} | "
                         f"{str(r.get('reason') or '')[:160]} |")
    else:
        lines.append("none")
    lines += ["", "## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figs]
    path = out / "REPORT.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _args(args: tuple[Any, ...]) -> str:
    text = json.dumps(list(args), separators=(", ", ": "))
    return text if len(text) <= 60 else text[:57] + "...]"


def _grid_tables(rows: list[dict[str, Any]], c: Campaign) -> list[str]:
    """Success per grid value and controller, one table per grid parameter."""
    out: list[str] = []
    for p in c.parameters:
        if p.kind != "grid":
            continue
        out += ["", f"## Success against `{p.name}`", "",
                "| " + p.name + " | " + " | ".join(c.controllers) + " |",
                "|---|" + "---|" * len(c.controllers)]
        for v in p.args:
            text = json.dumps(v, separators=(",", ":")) if isinstance(v, list) else v
            cells = []
            for k in c.controllers:
                rs = [r for r in rows if r.get("controller") == k and r.get(p.name) == text]
                ok = sum(r.get("outcome") == "completed" for r in rs)
                e = percentiles([r[ERR] for r in rs if _ran(r)], (50,))[0]
                cells.append(f"{ok}/{len(rs)}, err p50 {_f(e)}" if rs else "-")
            out.append(f"| {text} | " + " | ".join(cells) + " |")
    return out
