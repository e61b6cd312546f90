"""``offboard``: fly the adaptive saturated backstepping controller over MAVLink.

The full console script: the vehicle commands of :mod:`offboard.cli` (run, check, init)
plus demo (the main job), plot, sitl (the bundled autopilot), simulate and repro
(offline), netem (fault injection).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import Any

from offboard.cli import (
    EXIT_CONFIG,
    EXIT_FAIL,
    EXIT_OK,
    _nonneg_ms,
    _read_key,
    _url_host,
    add_vehicle_commands,
    cmd_check,
    cmd_run,
    configs_dir,
    run_parsed,
)


def cmd_simulate(a: argparse.Namespace) -> int:
    """Offline closed loop: no sockets."""
    from offboard.config import load_mission
    from offboard.log import write_csv, write_json
    from sitl.offline import simulate
    from sitl.plantconfig import load_plant

    mission = load_mission(a.mission)
    plant = load_plant(a.plant)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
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

    for what, url in (("--connect", a.connect), ("--gcs", a.gcs), ("--bind", a.bind)):
        host = _url_host(url)
        if host is not None and not is_loopback(host) and not a.allow_remote:
            print(f"error: {what} {url}: {host} is not a loopback address; the SITL binds "
                  f"loopback unless told otherwise (--allow-remote)", file=sys.stderr)
            return EXIT_CONFIG
    plant_cfg = load_plant(a.plant)
    ap_cfg = autopilot_config(plant_cfg, a.autopilot)
    raw = plant_cfg.raw
    nz = raw["noise"]
    bind = None if a.bind in (None, "", "none") else a.bind
    if not a.connect.startswith("udpout:"):
        bind = None
    opts = ServerOptions(
        url=a.connect, bind=bind, gcs_url=a.gcs, lockstep=a.lockstep,
        lockstep_timeout_s=a.lockstep_timeout, speed=a.speed, duration_s=a.duration,
        truth_log=a.log or raw["truth_log"]["path"], truth_rate_hz=raw["truth_log"]["rate_hz"],
        physics_rate_hz=plant_cfg.physics_rate_hz,
        noise=Noise(nz["seed"], nz["pos_m"], nz["vel_m_s"], nz["att_rad"], nz["rate_rad_s"]),
        signing_key=_read_key(a.signing_key_file) if a.signing_key_file else None,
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
    from offboard_lab.flightplots import write_plots

    try:
        files = write_plots(a.dir)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    for f in files:
        print(f)
    return EXIT_OK


def cmd_demo(a: argparse.Namespace) -> int:
    """The README's main job: the cargo flight over MAVLink against the bundled SITL."""
    from offboard_lab.demo import run_demo

    return run_demo(a.out, realtime=a.realtime, autopilot=a.autopilot,
                    mission=a.mission, plant=a.plant)


def cmd_netem(a: argparse.Namespace) -> int:
    """The fault-injection UDP relay (loopback only)."""
    from offboard_lab import netem

    return int(netem.main(a.args))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    p = argparse.ArgumentParser(prog="offboard", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="fly a mission offline against a plant (no sockets)")
    s.add_argument("mission", help="mission YAML")
    s.add_argument("--plant", required=True, help="plant YAML")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--duration", type=float, default=None, help="override duration_s")
    s.add_argument("--log-rate-hz", type=float, default=None,
                   help="decimate flight.csv to this rate (default: every controller tick)")
    s.add_argument("--plot", action="store_true", help="also write PNG plots")
    s.set_defaults(func=cmd_simulate)

    r = sub.add_parser("repro", help="reproduce the paper's Sec. V with figures and a report")
    r.add_argument("--out", default="out/repro", help="output directory")
    r.set_defaults(func=cmd_repro)

    q = sub.add_parser("sitl", help="run the bundled SITL: an emulated autopilot on MAVLink")
    q.add_argument("--plant", default=str(configs_dir() / "plants" / "demo.yaml"),
                   help="plant YAML (default: configs/plants/demo.yaml)")
    q.add_argument("--connect", default="udpout:127.0.0.1:14540",
                   help="pymavlink URL of the companion link (default udpout:127.0.0.1:14540)")
    q.add_argument("--bind", default="127.0.0.1:14580",
                   help="source address for a udpout link (default 127.0.0.1:14580; 'none')")
    q.add_argument("--gcs", default=None, help="second stream for a ground station, "
                   "e.g. udpout:127.0.0.1:14550")
    tm = q.add_mutually_exclusive_group()
    tm.add_argument("--lockstep", action="store_true",
                    help="advance only after the companion answers each state")
    tm.add_argument("--speed", type=float, default=1.0, help="real-time factor (default 1)")
    q.add_argument("--lockstep-timeout", type=float, default=0.5,
                   help="wall seconds to wait for an answer in lockstep (default 0.5)")
    q.add_argument("--busy-poll-ms", type=_nonneg_ms, default=None, metavar="MS",
                   help="lockstep: spin this long for the answer before blocking "
                        "(default 2 on two or more CPUs, else 0)")
    q.add_argument("--autopilot", choices=("px4", "ardupilot"), default=None,
                   help="dialect (default: the plant's autopilot.dialect)")
    q.add_argument("--log", default=None, help="truth log CSV (true state and mass)")
    q.add_argument("--duration", type=float, default=None, help="stop after this sim time (s)")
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
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``offboard`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["netem"]:  # its own parser: argparse.REMAINDER drops leading options
        from offboard_lab import netem

        return int(netem.main(argv[1:]))
    return run_parsed(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())


if __name__ == "__main__":
    sys.exit(main())
