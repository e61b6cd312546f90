"""``offboard campaign CAMPAIGN.yaml --out DIR``: Monte Carlo campaigns of offline (or
``--link``: MAVLink SITL) flights on local processes or Ray (``docs/campaigns.md``).

:mod:`.spec` loads a campaign and expands it into runs, :mod:`.runner` flies one run into
one results row, :mod:`.engines` spreads the runs over processes or Ray and keeps the rows
on disk, :mod:`.report` writes ``REPORT.md`` and the figures.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path
from typing import Any

# the public names, imported when first used: the ``offboard`` CLI builds its parser from
# add_parser() without loading the campaign machinery
_LAZY = {"Campaign": "spec", "Run": "spec", "expand": "spec", "load_campaign": "spec",
         "columns": "runner", "fly": "runner", "run_row": "runner",
         "read_results": "engines"}

__all__ = ["Campaign", "Run", "add_parser", "columns", "expand", "fly", "load_campaign",
           "read_results", "run_campaign", "run_row"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def run_campaign(campaign_file: str | Path, out_dir: str | Path, *, jobs: int | None = None,
                 engine: str = "local", address: str | None = None, link: bool = False,
                 max_runs: int | None = None, worst: int | None = None, report: bool = True,
                 progress: bool = True) -> dict[str, Any]:
    """Run (or resume) a campaign into ``out_dir``; returns counts and the report's path.

    Raises ConfigError for a bad campaign, UsageError for an ``out_dir`` holding another
    campaign, KeyboardInterrupt (after saving every finished row) on Ctrl-C."""
    from offboard.cli import check_out_dir
    from offboard_lab.campaign.engines import (
        Progress,
        ResultsStore,
        default_jobs,
        run_local,
        run_ray,
    )
    from offboard_lab.campaign.runner import columns
    from offboard_lab.campaign.spec import expand, load_campaign

    c = load_campaign(campaign_file)
    if link:
        from offboard_lab.campaign.spec import build_configs
        from sitl.plantconfig import autopilot_config

        for v in c.vehicles:  # the SITL needs the plant's thrust and torque maxima
            autopilot_config(build_configs(c, list(c.overrides), v.name)[1])
    out = check_out_dir(out_dir, "--out")
    runs = expand(c)
    store = ResultsStore(out, c, columns(c), "link" if link else "offline")
    todo = [r for r in runs if r.run_id not in store.done]
    if max_runs is not None:
        todo = todo[:max_runs]
    jobs = jobs or default_jobs(link)
    done0 = len(runs) - sum(r.run_id not in store.done for r in runs)
    bar = Progress(done0 + len(todo), done0, enabled=progress)

    def sink(rows: list[dict[str, Any]]) -> None:
        store.append(rows)
        bar.update(rows)

    t0 = time.monotonic()
    try:
        if todo:
            if engine == "ray":
                run_ray(c, todo, sink, address=address, cpus=jobs, link=link)
            else:
                run_local(c, todo, sink, jobs=jobs, link=link)
    finally:
        bar.close()
        store.close()
    wall = time.monotonic() - t0
    rows = store.rows()
    res: dict[str, Any] = {"runs": len(runs), "done": len(rows), "new": len(todo),
                           "wall_s": wall, "out": str(out), "report": None}
    if report and rows:
        from offboard_lab.campaign.report import write_report

        res["report"] = str(write_report(c, out, rows, {r.run_id: r for r in runs}, link=link,
                                         worst=worst, wall_s=wall, engine=engine))
    return res


def cmd_campaign(a: argparse.Namespace) -> int:
    """The ``campaign`` subcommand."""
    from offboard.cli import UsageError
    from offboard_lab.campaign.engines import EngineError, read_results

    if a.address is not None and a.engine != "ray":
        raise UsageError("--address", a.address, "is the Ray cluster's: give --engine ray")
    try:
        res = run_campaign(a.campaign, a.out, jobs=a.jobs, engine=a.engine, address=a.address,
                           link=a.link, max_runs=a.max_runs, worst=a.worst,
                           report=not a.no_report, progress=not a.quiet)
    except (KeyboardInterrupt, EngineError) as exc:
        done = len(read_results(Path(a.out) / "results.csv")) if (
            Path(a.out) / "results.csv").exists() else 0
        what = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"error: {exc}"
        print(f"offboard campaign: {what}; {done} finished runs kept in "
              f"{a.out}/results.csv (the same command resumes)", file=sys.stderr)
        return 130 if isinstance(exc, KeyboardInterrupt) else 1
    print(f"offboard campaign: {res['done']} of {res['runs']} runs in {res['out']}/results.csv"
          f" ({res['new']} new, {res['wall_s']:.1f} s)"
          + (f"; report {res['report']}" if res["report"] else ""))
    return 0


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``campaign`` to the ``offboard`` subcommands."""
    from offboard.cli import host_port

    def address(text: str) -> str:
        if text == "auto" or text.startswith("ray://"):
            return text
        if not host_port(text) or text == "none":
            raise argparse.ArgumentTypeError(f"{text!r}: allowed auto, HOST:PORT or "
                                             "ray://HOST:PORT")
        return text

    def positive(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = 0
        if not 1 <= v <= 100_000:
            raise argparse.ArgumentTypeError(f"{text!r}: allowed an integer in [1, 100000]")
        return v

    def count(text: str) -> int:
        if text.isdigit() and int(text) <= 20:
            return int(text)
        raise argparse.ArgumentTypeError(f"{text!r}: allowed an integer in [0, 20]")

    p: argparse.ArgumentParser = sub.add_parser(
        "campaign", help="Monte Carlo campaign of flights: results.csv, REPORT.md, plots")
    p.add_argument("campaign", help="campaign YAML (docs/campaigns.md)")
    p.add_argument("--out", required=True, help="output directory (a re-run resumes there)")
    p.add_argument("--jobs", type=positive, default=None, metavar="N",
                   help="worker processes (default: all cores; half of them with --link)")
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local processes (default) or Ray (pip install 'offboard[ray]')")
    p.add_argument("--address", type=address, default=None, metavar="auto|HOST:PORT",
                   help="the Ray cluster (default: a local Ray instance of --jobs CPUs)")
    p.add_argument("--link", action="store_true",
                   help="fly each run through the MAVLink SITL in lockstep (much slower)")
    p.add_argument("--max-runs", type=positive, default=None, metavar="N",
                   help="stop after N new runs (the same command resumes)")
    p.add_argument("--worst", type=count, default=None, metavar="N",
                   help="re-fly the N worst runs for the report's trajectories "
                        "(default: the campaign's report.worst, 3)")
    p.add_argument("--no-report", action="store_true", help="results.csv only")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    p.set_defaults(func=cmd_campaign)
    return p
