"""``offboard demo``: fly the cargo mission over MAVLink against the bundled SITL.

Starts ``offboard sitl`` as a child process on free loopback ports (lockstep unless
``realtime``), flies ``configs/missions/demo.yaml`` against ``configs/plants/demo.yaml``
with the live runner, scores the flight against the SITL's truth log, writes the
plots and prints a short table. The child is stopped on every exit path.
"""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from offboard.cli import configs_dir
from offboard.config import load_mission
from offboard.log import read_csv, write_json
from offboard.runtime.runner import Runner, RunOptions
from offboard.summary import score_against_truth
from offboard_lab.flightplots import write_plots


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_sitl(plant: str, app_port: int, sitl_port: int, *, lockstep: bool, truth: Path,
               autopilot: str, duration_s: float, extra: list[str] | None = None
               ) -> subprocess.Popen:
    """Start ``offboard sitl`` as a child process sending to ``app_port``."""
    cmd = [sys.executable, "-m", "offboard_lab.cli", "sitl", "--plant", plant,
           "--connect", f"udpout:127.0.0.1:{app_port}", "--bind", f"127.0.0.1:{sitl_port}",
           "--autopilot", autopilot, "--log", str(truth), "--duration", f"{duration_s:g}",
           "--quiet"]
    if lockstep:
        cmd.append("--lockstep")
    cmd += extra or []
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL)


def stop_child(p: subprocess.Popen, timeout_s: float = 5.0) -> None:
    """Terminate the child (by its PID), kill it if it does not stop."""
    if p.poll() is not None:
        return
    p.terminate()
    try:
        p.wait(timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait(timeout_s)


def fly_against_sitl(mission: Any, plant_file: str | Path, out: Path, *, autopilot: str,
                     lockstep: bool = True, status_line: bool = False,
                     max_wall_s: float = 600.0, extra: list[str] | None = None
                     ) -> tuple[int, Runner]:
    """``mission`` flown by the live runner against an ``offboard sitl`` child on free
    loopback ports (its truth log ``out/truth.csv``, long enough for the whole plan); the
    child is stopped on every exit path. Returns the exit code and the runner."""
    app_port, sitl_port = free_udp_port(), free_udp_port()
    while sitl_port == app_port:
        sitl_port = free_udp_port()
    m = mission
    total = (m.prime_s + m.takeoff.hold_s + m.takeoff.duration_s + m.duration_s
             + m.landing.duration_s + 60.0)
    child = start_sitl(str(plant_file), app_port, sitl_port, lockstep=lockstep,
                       truth=out / "truth.csv", autopilot=autopilot, duration_s=total,
                       extra=extra)
    try:
        runner = Runner(m, RunOptions(url=f"udpin:127.0.0.1:{app_port}", out_dir=str(out),
                                      lockstep=lockstep, status_line=status_line,
                                      max_wall_s=max_wall_s))
        code = runner.run()
    finally:
        stop_child(child)
    return code, runner


def score(out: Path) -> dict[str, Any]:
    """Score the flight in ``out`` against the SITL's truth log
    (:func:`offboard.summary.score_against_truth`)."""
    if not (out / "flight.csv").exists() or not (out / "truth.csv").exists():
        return {}
    return score_against_truth(read_csv(out / "flight.csv"), read_csv(out / "truth.csv"))


def run_demo(out_dir: str, *, realtime: bool = False, autopilot: str = "px4",
             mission: str | None = None, plant: str | None = None) -> int:
    """Fly the demo; returns the exit code."""
    root = configs_dir()
    mission_file = mission or str(root / "missions" / "demo.yaml")
    plant_file = plant or str(root / "plants" / "demo.yaml")
    m = load_mission(mission_file)
    from sitl.plantconfig import autopilot_config, load_plant

    autopilot_config(load_plant(plant_file), autopilot)  # validate before starting anything
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    wall0 = time.monotonic()
    code, _ = fly_against_sitl(m, plant_file, out, autopilot=autopilot, lockstep=not realtime,
                               status_line=True)
    wall = time.monotonic() - wall0
    summary_file = out / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.exists() else {}
    sc = score(out)
    summary["demo"] = {"score": sc, "wall_s": wall, "lockstep": not realtime,
                       "autopilot": autopilot, "mission": mission_file, "plant": plant_file}
    if sc.get("m_true_final_kg") is not None:
        summary["m_true_final_kg"] = sc["m_true_final_kg"]
    write_json(summary_file, summary)
    try:
        figs = write_plots(out)
    except ValueError:
        figs = []
    _print_table(summary, sc, wall, out, figs, realtime, autopilot, m.controller.output,
                 m.rate_hz)
    return code


def _f(x: Any, fmt: str = ".3f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(
        x, fmt)


def _print_table(s: dict[str, Any], sc: dict[str, Any], wall: float, out: Path,
                 figs: list[Path], realtime: bool, autopilot: str, output: str,
                 rate_hz: float) -> None:
    mode = "real time" if realtime else "lockstep"
    sim_t = s.get("duration_s") or 0.0
    lines = [
        "",
        f"offboard demo: {autopilot.upper()} SITL ({mode}), {output} output at {rate_hz:g} Hz"
        f" -> {s.get('exit_reason')}",
        f"  tracking error, last 10 s   mean {_f(s.get('ss_mean_err_m'))} m, "
        f"max {_f(s.get('ss_max_err_m'))} m; against the SITL's truth mean "
        f"{_f(sc.get('truth_ss_mean_err_m'))} m",
        f"  attitude while tracking     tilt RMS {_f(s.get('tilt_rms_deg'), '.1f')} deg, rate "
        f"command at its clip {_f(100 * (s.get('rate_clip_share') or 0.0), '.1f')} %, m_hat at "
        f"a bound {_f(100 * (s.get('m_hat_pinned_share') or 0.0), '.1f')} %",
    ]
    ph = sc.get("phases", [])
    if ph:
        lines.append("  max error per mass phase    " + ", ".join(
            f"{p['m_true_kg']:.2f} kg: {p['max_err_m']:.3f} m" for p in ph))
    if sc.get("m_hat_final_kg") is not None:
        rel = sc.get("m_hat_rel_err") or 0.0
        lines.append(f"  m_hat vs true mass          {sc['m_hat_final_kg']:.3f} kg vs "
                     f"{sc['m_true_final_kg']:.3f} kg ({100 * rel:+.1f}%)")
    lines.append(f"  peak thrust vs bounds       {_f(s.get('max_thrust_n'))} N; rigorous "
                 f"{_f(s.get('thrust_bound_rigorous_n'))} N, (28) "
                 f"{_f(s.get('thrust_bound_paper_n'))} N; clips {s.get('thrust_clips')}")
    lines.append(f"  link                        {s.get('states_received')} states, "
                 f"{s.get('setpoints_sent')} setpoints, latency p50 "
                 f"{_f(s.get('tick_latency_p50_ms'))} ms, p99 "
                 f"{_f(s.get('tick_latency_p99_ms'))} ms, missed ticks {s.get('missed_ticks')}")
    lines.append(f"  wall time                   {wall:.1f} s for {sim_t:.1f} s of flight")
    lines.append(f"  files in {out}/             flight.csv, summary.json, telemetry.tlog, "
                 f"truth.csv, " + ", ".join(f.name for f in figs))
    print("\n".join(lines))
