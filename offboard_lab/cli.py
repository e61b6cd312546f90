"""``offboard``: fly the adaptive saturated backstepping controller over MAVLink.

The full console script: the vehicle commands of :mod:`offboard.cli` (run, check, init)
plus demo (the main job), plot, sitl (the bundled autopilot), simulate and repro
(offline), netem (fault injection), campaign (Monte Carlo campaigns).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from pathlib import Path
from typing import Any

from offboard.cli import (
    EXIT_CONFIG,
    EXIT_FAIL,
    EXIT_OK,
    Parser,
    UsageError,
    _nonneg_ms,
    add_vehicle_commands,
    check_out_dir,
    check_out_file,
    cmd_check,
    cmd_run,
    configs_dir,
    exit_code_of,
    host_port,
    link_url,
    number_in,
    parse_link_url,
    run_parsed,
    shown,
    split_host_port,
)
from offboard.config import ConfigError
from offboard.link.keyfile import read_signing_key


def cmd_simulate(a: argparse.Namespace) -> int:
    """Offline closed loop: no sockets."""
    from offboard.config import load_mission
    from offboard.log import write_csv, write_json
    from sitl.offline import simulate
    from sitl.plantconfig import load_plant

    mission = load_mission(a.mission)
    plant = load_plant(a.plant)
    out = check_out_dir(a.out, "--out")
    rec = simulate(mission, plant, duration_s=a.duration)
    rec.summary["mission"] = str(a.mission)
    rec.summary["plant"] = str(a.plant)
    every = max(1, int(round(mission.rate_hz / a.log_rate_hz))) if a.log_rate_hz else 1
    write_csv(out / "flight.csv", rec.columns, every=every)
    write_json(out / "summary.json", rec.summary)
    if a.plot:
        from offboard_lab.flightplots import write_plots

        write_plots(out)
    _print_summary(rec.summary)
    return EXIT_OK if rec.summary["exit_reason"] == "completed" else EXIT_FAIL


def _print_summary(s: dict[str, Any]) -> None:
    keys = ("exit_reason", "duration_s", "output", "controller_rate_hz", "ss_mean_err_m",
            "ss_max_err_m", "max_err_m", "t_conv_s", "max_thrust_n", "thrust_bound_paper_n",
            "thrust_bound_rigorous_n", "thrust_clips", "m_hat_final_kg", "m_true_final_kg",
            "realtime_factor")
    for k in keys:
        v = s.get(k)
        if isinstance(v, float):
            v = f"{v:.4g}"
        print(f"  {k:24s} {v}")


def cmd_repro(a: argparse.Namespace) -> int:
    """The paper's Sec. V."""
    check_out_dir(a.out, "--out")
    from offboard_lab import repro

    s = repro.run(a.out)
    out = Path(a.out)
    print(f"offboard repro: wrote {out}/summary.json, {out}/REPORT.md and "
          f"{len(s['figures'])} figures")
    rows = [("case_i", "case i (0.3, 0.2)"), ("case_ii", "case ii (0.9, 0.6)"),
            ("cargo_adaptive", "cargo, adaptive"), ("cargo_baseline", "cargo, non-adaptive")]
    print(f"  {'scenario':22s} {'ss mean err':>12s} {'max T':>8s} {'(28)':>7s} "
          f"{'rigorous':>9s} {'m_hat end':>10s} {'m true':>7s}")
    for k, label in rows:
        r = s[k]
        print(f"  {label:22s} {r['ss_mean_err_m']:10.4f} m {r['max_thrust_n']:6.3f} N "
              f"{r['thrust_bound_paper_n']:5.2f} N {r['thrust_bound_rigorous_n']:7.2f} N "
              f"{r['m_hat_final_kg']:8.4f} kg {r['m_true_final_kg']:5.2f}")
    print(f"  Lyapunov identity: max |dV/dt - (23)| = {s['lyapunov_residual_max']:.3g}, "
          f"max |(23)| = {s['lyapunov_rhs_max']:.3g} (relative {s['lyapunov_relative']:.2e})")
    return EXIT_OK


def cmd_sitl(a: argparse.Namespace) -> int:
    """The bundled SITL: an emulated PX4 / ArduPilot on MAVLink around the plant."""
    from offboard.link.connection import is_loopback
    from sitl.dynamics import Plant
    from sitl.plantconfig import autopilot_config, load_plant
    from sitl.server import Noise, ServerOptions, SitlServer, serve

    # argparse checked the syntax of --connect, --gcs and --bind; the hosts must be on
    # loopback unless --allow-remote
    hosts = [("--connect", a.connect, parse_link_url(a.connect).host)]
    if a.gcs is not None:
        hosts.append(("--gcs", a.gcs, parse_link_url(a.gcs).host))
    if a.bind not in (None, "", "none"):
        hosts.append(("--bind", a.bind, split_host_port(a.bind, lo_port=0)[0]))
    for what, url, host in hosts:
        if host is not None and not is_loopback(host) and not a.allow_remote:
            print(f"error: {what} {shown(url)}: {host} is not a loopback address; the SITL binds "
                  f"loopback unless told otherwise (--allow-remote)", file=sys.stderr)
            return EXIT_CONFIG
    plant_cfg = load_plant(a.plant)
    ap_cfg = autopilot_config(plant_cfg, a.autopilot)
    raw = plant_cfg.raw
    nz = raw["noise"]
    bind = None if a.bind in (None, "", "none") else a.bind
    if not a.connect.startswith("udpout:"):
        bind = None
    truth_log = a.log if a.log is not None else raw["truth_log"]["path"]
    if truth_log is not None:
        try:
            check_out_file(truth_log, "--log")
        except UsageError as exc:
            if a.log is not None:
                raise
            raise ConfigError(str(a.plant), "truth_log.path", truth_log, exc.why) from None
    key = None
    if a.signing_key_file is not None:
        key = read_signing_key(a.signing_key_file)
        print(f"offboard sitl: signing with the key in {a.signing_key_file}", file=sys.stderr,
              flush=True)
    opts = ServerOptions(
        url=a.connect, bind=bind, gcs_url=a.gcs, lockstep=a.lockstep,
        lockstep_timeout_s=a.lockstep_timeout, speed=a.speed, duration_s=a.duration,
        truth_log=truth_log, truth_rate_hz=raw["truth_log"]["rate_hz"],
        physics_rate_hz=plant_cfg.physics_rate_hz,
        noise=Noise(nz["seed"], nz["pos_m"], nz["vel_m_s"], nz["att_rad"], nz["rate_rad_s"],
                    tuple(nz["vel_bias_ned_m_s"])),
        signing_key=key,
        quiet=a.quiet,
        busy_poll_s=None if a.busy_poll_ms is None else a.busy_poll_ms / 1000.0,
    )
    params = plant_cfg.params
    if not params.ground:
        from dataclasses import replace

        params = replace(params, ground=True)
    plant = Plant(params, s=plant_cfg.initial_state)
    try:
        server = SitlServer(plant, ap_cfg, opts)
    except OSError as exc:
        print(f"error: cannot open {a.connect}"
              f"{' (bind ' + bind + ')' if bind else ''}: {exc.strerror or exc}",
              file=sys.stderr)
        return EXIT_CONFIG
    serve(server)
    return EXIT_OK


def cmd_check_plant(a: argparse.Namespace) -> int:
    """``check`` with ``--plant``: the plant's maximum thrust joins the thrust verdict."""
    plant_tmax = None
    if a.plant:
        from sitl.plantconfig import load_plant

        plant_tmax = load_plant(a.plant).params.thrust_max_n
    return cmd_check(a, plant_tmax)


def cmd_run_plot(a: argparse.Namespace) -> int:
    """``run`` with ``--plot``: the figures after the flight."""
    code = cmd_run(a)
    if a.plot and (Path(a.out) / "flight.csv").exists():
        from offboard_lab.flightplots import write_plots

        with contextlib.suppress(ValueError):
            write_plots(a.out)
    return code


def cmd_plot(a: argparse.Namespace) -> int:
    """PNG figures of a flight directory."""
    d = Path(a.dir)
    if not a.dir or not d.is_dir():
        why = ("an empty path" if not a.dir else "does not exist"
               if not os.path.lexists(d) else "is not a directory")
        raise UsageError("DIR", a.dir, f"{why}; allowed a flight directory (with flight.csv)")
    # what is read or written there must be a regular file: a FIFO would hang the read
    for f in [d / n for n in ("flight.csv", "truth.csv", "summary.json")] + sorted(
            d.glob("*.png")):
        if os.path.lexists(f) and not f.is_file():
            raise UsageError("DIR", a.dir, f"{f.name} is not a regular file: not read")
    if not (d / "flight.csv").exists():
        raise UsageError("DIR", a.dir, "has no flight.csv; allowed a directory written by "
                                       "offboard run, simulate or demo")
    if not os.access(d, os.W_OK | os.X_OK):
        raise UsageError("DIR", a.dir, "is not writable (the figures go there)")
    from offboard_lab.flightplots import write_plots

    try:
        files = write_plots(d)
    except KeyError as exc:
        raise UsageError("DIR", a.dir, f"flight.csv has no column {exc}") from None
    except (OSError, ValueError) as exc:
        raise UsageError("DIR", a.dir, str(exc)) from None
    for f in files:
        print(f)
    return EXIT_OK


def cmd_demo(a: argparse.Namespace) -> int:
    """The README's main job: the cargo flight over MAVLink against the bundled SITL."""
    check_out_dir(a.out, "--out")
    from offboard_lab.demo import run_demo

    return run_demo(a.out, realtime=a.realtime, autopilot=a.autopilot,
                    mission=a.mission, plant=a.plant)


def cmd_netem(a: argparse.Namespace) -> int:
    """The fault-injection UDP relay (loopback only)."""
    from offboard_lab import netem

    return int(netem.main(a.args))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    p = Parser(prog="offboard", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="fly a mission offline against a plant (no sockets)")
    s.add_argument("mission", help="mission YAML")
    s.add_argument("--plant", required=True, help="plant YAML")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--duration", type=number_in(0.0, 86400.0, "s"), default=None,
                   metavar="S", help="override duration_s (0 < S <= 86400)")
    s.add_argument("--log-rate-hz", type=number_in(0.0, 1e6, "Hz"), default=None, metavar="HZ",
                   help="decimate flight.csv to this rate (default: every controller tick)")
    s.add_argument("--plot", action="store_true", help="also write PNG plots")
    s.set_defaults(func=cmd_simulate)

    r = sub.add_parser("repro", help="reproduce the paper's Sec. V with figures and a report")
    r.add_argument("--out", default="out/repro", help="output directory")
    r.set_defaults(func=cmd_repro)

    q = sub.add_parser("sitl", help="run the bundled SITL: an emulated autopilot on MAVLink")
    q.add_argument("--plant", default=str(configs_dir() / "plants" / "demo.yaml"),
                   help="plant YAML (default: configs/plants/demo.yaml)")
    q.add_argument("--connect", default="udpout:127.0.0.1:14540", type=link_url, metavar="URL",
                   help="pymavlink URL of the companion link (default udpout:127.0.0.1:14540)")
    q.add_argument("--bind", default="127.0.0.1:14580", type=host_port, metavar="HOST:PORT",
                   help="source address for a udpout link (default 127.0.0.1:14580; 'none')")
    q.add_argument("--gcs", default=None, type=link_url, metavar="URL",
                   help="second stream for a ground station, e.g. udpout:127.0.0.1:14550")
    tm = q.add_mutually_exclusive_group()
    tm.add_argument("--lockstep", action="store_true",
                    help="advance only after the companion answers each state")
    tm.add_argument("--speed", type=number_in(0.0, 1000.0, "x real time"), default=1.0,
                    metavar="X", help="real-time factor, 0 < X <= 1000 (default 1)")
    q.add_argument("--lockstep-timeout", type=number_in(0.0, 3600.0, "s"), default=0.5,
                   metavar="S",
                   help="wall seconds to wait for an answer in lockstep (default 0.5)")
    q.add_argument("--busy-poll-ms", type=_nonneg_ms, default=None, metavar="MS",
                   help="lockstep: spin this long for the answer before blocking "
                        "(default 2 on two or more CPUs, else 0)")
    q.add_argument("--autopilot", choices=("px4", "ardupilot"), default=None,
                   help="dialect (default: the plant's autopilot.dialect)")
    q.add_argument("--log", default=None, help="truth log CSV (true state and mass)")
    q.add_argument("--duration", type=number_in(0.0, 1e9, "s"), default=None, metavar="S",
                   help="stop after this sim time (s)")
    q.add_argument("--signing-key-file", default=None, help="MAVLink 2 signing key")
    q.add_argument("--quiet", action="store_true", help="no status lines on stderr")
    q.add_argument("--allow-remote", action="store_true",
                   help="allow non-loopback addresses (the SITL obeys whoever reaches it)")
    q.set_defaults(func=cmd_sitl)

    v = add_vehicle_commands(sub)
    v["check"].add_argument("--plant", default=None, help="plant YAML (its maximum thrust)")
    v["check"].set_defaults(func=cmd_check_plant)
    v["run"].add_argument("--plot", action="store_true", help="write the plots after the flight")
    v["run"].set_defaults(func=cmd_run_plot)

    d = sub.add_parser("demo", help="the demo flight: cargo mission against the bundled SITL")
    d.add_argument("--out", default="out/demo", help="output directory (default out/demo)")
    d.add_argument("--realtime", action="store_true", help="real time instead of lockstep")
    d.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    d.add_argument("--mission", default=str(configs_dir() / "missions" / "demo.yaml"))
    d.add_argument("--plant", default=str(configs_dir() / "plants" / "demo.yaml"))
    d.set_defaults(func=cmd_demo)

    pl = sub.add_parser("plot", help="write the PNG figures of a flight directory")
    pl.add_argument("dir", help="directory with flight.csv (and truth.csv)")
    pl.set_defaults(func=cmd_plot)

    ne = sub.add_parser("netem", add_help=False,
                        help="fault-injection UDP relay between app and SITL (loopback only); "
                             "see offboard netem --help")
    ne.add_argument("args", nargs=argparse.REMAINDER)
    ne.set_defaults(func=cmd_netem)

    from offboard_lab.campaign import add_parser as add_campaign_parser

    add_campaign_parser(sub)  # offboard campaign CAMPAIGN.yaml --out DIR (docs/campaigns.md)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``offboard`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["netem"]:  # its own parser: argparse.REMAINDER drops leading options
        from offboard_lab import netem

        return int(netem.main(argv[1:]))
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse: a usage error exits 2 (one line), --help 0
        return exit_code_of(exc)
    return run_parsed(args)


if __name__ == "__main__":
    sys.exit(main())
