"""Hostile command lines: every one is refused fast, in one line on stderr, exit code 2.

``test_hostile_command_line`` runs a table of argument vectors for every subcommand
(run, check, sitl, simulate, demo, repro, netem, plot, init), plus a few hostile config
files written to ``tmp_path`` and handed to ``check`` / ``run`` / ``sitl``, each as
``python -m offboard_lab.cli ARGS`` in a child process with stdin closed. Each must exit
2 with exactly one stderr line, no traceback, that line starting with ``error:`` (our
own checks) or ``offboard ...: error:`` (argparse's, one line), naming the argument and
the value, within a wall-clock bound (a hang guard: a negative --speed used to spin
forever, a FIFO used to block a read). No case starts a flight: where a case needs a
valid link URL it names an unused loopback port, and the refusal comes before any
socket is opened.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from sitl_helpers import free_udp_ports

ROOT = Path(__file__).resolve().parent.parent
MISSION = str(ROOT / "configs" / "missions" / "demo.yaml")
PLANT = str(ROOT / "configs" / "plants" / "demo.yaml")
CASE_SECONDS = 15.0  # a hang guard, not a benchmark: each refusal takes well under 2 s
LAST_LINE = re.compile(r"^(error: |offboard(?: [a-z]+)?: error: )")


@dataclass(frozen=True)
class Case:
    """``build(tmp_path) -> argv``; every fragment must be in the error line."""

    build: Callable[[Path], list[str]]
    frags: tuple[str, ...]


def argv(*args: str) -> Callable[[Path], list[str]]:
    """A fixed argument vector; ``{T}`` is replaced by the test's tmp_path, ``{P}`` by an
    unused loopback port."""

    def build(tmp: Path) -> list[str]:
        port = str(free_udp_ports(1)[0])
        return [a.replace("{T}", str(tmp)).replace("{P}", port) for a in args]

    return build


def case(*args: str, frags: tuple[str, ...]) -> Case:
    return Case(argv(*args), frags)


def _files(tmp: Path) -> None:
    """What the cases point at: a regular file, a FIFO, a directory."""
    (tmp / "afile").write_text("not a directory\n")
    (tmp / "adir").mkdir(exist_ok=True)
    if not (tmp / "fifo").exists():
        os.mkfifo(tmp / "fifo")
    (tmp / "short.key").write_bytes(b"123")
    (tmp / "plotdir").mkdir(exist_ok=True)
    (tmp / "plotdir" / "flight.csv").write_text("t_s\n0.0\n0.1\n")
    (tmp / "fifodir").mkdir(exist_ok=True)
    if not (tmp / "fifodir" / "flight.csv").exists():
        os.mkfifo(tmp / "fifodir" / "flight.csv")


def _unwritable(tmp: Path) -> list[str]:
    ro = tmp / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    if os.access(ro, os.W_OK):
        pytest.skip("running as root: a 0o500 directory is writable (the /proc cases cover "
                    "an output directory that cannot be made)")
    return ["run", MISSION, "--connect", f"udpin:127.0.0.1:{free_udp_ports(1)[0]}",
            "--out", str(ro / "out"), "--quiet"]


def _mission(edits: dict[str, object], extra: list[str], name: str = "m.yaml"
             ) -> Callable[[Path], list[str]]:
    """A copy of the demo mission with ``edits`` (dotted keys) under tmp_path."""

    def build(tmp: Path) -> list[str]:
        d = yaml.safe_load(Path(MISSION).read_text())
        for k, v in edits.items():
            node = d
            *path, last = k.split(".")
            for p in path:
                node = node.setdefault(p, {})
            node[last] = v
        f = tmp / name
        f.write_text(yaml.safe_dump(d))
        port = str(free_udp_ports(1)[0])
        return [a.replace("{M}", str(f)).replace("{T}", str(tmp)).replace("{P}", port)
                for a in extra]

    return build


def _plant_truth_under_file(tmp: Path) -> list[str]:
    d = yaml.safe_load(Path(PLANT).read_text())
    d.setdefault("truth_log", {})["path"] = str(tmp / "afile" / "truth.csv")
    f = tmp / "plant.yaml"
    f.write_text(yaml.safe_dump(d))
    a, b = free_udp_ports(2)
    return ["sitl", "--plant", str(f), "--connect", f"udpout:127.0.0.1:{a}", "--bind",
            f"127.0.0.1:{b}", "--duration", "1", "--quiet"]


RUN = ("run", MISSION, "--out", "{T}/out", "--quiet")
OK_URL = "udpin:127.0.0.1:{P}"
SITL = ("sitl", "--quiet", "--duration", "1", "--connect", "udpout:127.0.0.1:{P}",
        "--bind", "none")
SIM = ("simulate", MISSION, "--plant", PLANT, "--out", "{T}/sim")
NETEM = ("netem", "--listen", "127.0.0.1:{P}", "--forward", "127.0.0.1:1", "--duration", "1",
         "--quiet")

CASES: dict[str, Case] = {
    # ---- run: link URLs
    "run_port_70000": case(*RUN, "--connect", "udpin:127.0.0.1:70000",
                           frags=("--connect", "70000", "1..65535")),
    "run_port_0": case(*RUN, "--connect", "udpout:127.0.0.1:0", frags=("--connect", "port 0")),
    "run_no_port": case(*RUN, "--connect", "udpin:127.0.0.1", frags=("--connect", "no port")),
    "run_port_not_a_number": case(*RUN, "--connect", "tcp:127.0.0.1:http",
                                  frags=("--connect", "'http'", "not a number")),
    "run_negative_port": case(*RUN, "--connect", "tcpin:127.0.0.1:-5", frags=("'-5'",)),
    "run_empty_host": case(*RUN, "--connect", "udpin::14540",
                           frags=("--connect", "udpin::14540", "host is empty")),
    "run_bad_ip": case(*RUN, "--connect", "udpout:999.1.1.1:14550", frags=("999.1.1.1",)),
    "run_three_colons": case(*RUN, "--connect", "udpin:::1:14540", frags=("--connect",)),
    "run_empty_url": case(*RUN, "--connect", "", frags=("--connect", "empty")),
    "run_url_with_space": case(*RUN, "--connect", "udpin:127.0.0.1: 14540",
                               frags=("--connect", "spaces")),
    "run_mcast": case(*RUN, "--connect", "mcast:239.0.0.1:14550", frags=("--connect", "mcast:")),
    "run_wsserver": case(*RUN, "--connect", "wsserver:127.0.0.1:5760", frags=("wsserver:",)),
    "run_ws": case(*RUN, "--connect", "ws://127.0.0.1:80", frags=("ws:", "not supported")),
    "run_unknown_scheme": case(*RUN, "--connect", "zmq:127.0.0.1:14540",
                               frags=("unknown scheme", "'zmq:'")),
    "run_upper_case_scheme": case(*RUN, "--connect", "UDPIN:127.0.0.1:14540",
                                  frags=("lower case",)),
    "run_baud_on_udp": case(*RUN, "--connect", "udpin:127.0.0.1:14540,57600",
                            frags=(",BAUD", "serial")),
    "run_serial_missing": case(*RUN, "--connect", "/dev/ttyNOPE_offboard,57600",
                               frags=("/dev/ttyNOPE_offboard", "does not exist")),
    "run_serial_baud_0": case(*RUN, "--connect", "/dev/null,0", frags=("baud '0'", "positive")),
    "run_serial_baud_text": case(*RUN, "--connect", "/dev/null,fast", frags=("baud 'fast'",)),
    "run_serial_baud_negative": case(*RUN, "--connect", "/dev/null,-9600",
                                     frags=("baud '-9600'",)),
    "run_program_as_device": case(*RUN, "--connect", sys.executable,
                                  frags=("regular file", "serial device")),
    "run_directory_as_device": case(*RUN, "--connect", "{T}/adir", frags=("a directory",)),
    "run_relative_device": case(*RUN, "--connect", "ttyUSB0", frags=("absolute device path",)),
    # ---- run: output directory, options, key file
    "run_out_is_file": case("run", MISSION, "--connect", OK_URL, "--out", "{T}/afile",
                            frags=("--out", "afile", "not a directory")),
    "run_out_under_file": case("run", MISSION, "--connect", OK_URL, "--out", "{T}/afile/sub",
                               frags=("--out", "afile is not a directory")),
    "run_out_proc": case("run", MISSION, "--connect", OK_URL, "--out", "/proc/version/x",
                         frags=("--out", "/proc/version/x")),
    "run_out_empty": case("run", MISSION, "--connect", OK_URL, "--out", "",
                          frags=("--out", "empty")),
    "run_out_unwritable": Case(_unwritable, ("--out", "not writable")),
    "run_busy_poll_nan": case(*RUN, "--busy-poll-ms", "nan", frags=("--busy-poll-ms", "'nan'")),
    "run_key_directory": case(*RUN, "--connect", OK_URL, "--signing-key-file", "{T}/adir",
                              frags=("adir", "directory")),
    "run_key_fifo": case(*RUN, "--connect", OK_URL, "--signing-key-file", "{T}/fifo",
                         frags=("fifo", "FIFO")),
    "run_key_dev_zero": case(*RUN, "--connect", OK_URL, "--signing-key-file", "/dev/zero",
                             frags=("/dev/zero", "device")),
    "run_key_short": case(*RUN, "--connect", OK_URL, "--signing-key-file", "{T}/short.key",
                          frags=("short.key", "3 bytes", "32 raw bytes")),
    "run_key_empty_path": case(*RUN, "--connect", OK_URL, "--signing-key-file", "",
                               frags=("empty path",)),
    "run_no_mission": case("run", frags=("mission",)),
    "run_missing_mission": case("run", "{T}/nope.yaml", "--connect", OK_URL,
                                frags=("nope.yaml", "not found")),
    # ---- check, init
    "check_directory": case("check", "{T}/adir", frags=("adir", "directory")),
    "check_plant_fifo": case("check", MISSION, "--plant", "{T}/fifo", frags=("fifo", "FIFO")),
    "check_unknown_option": case("check", MISSION, "--bogus", frags=("--bogus",)),
    "init_is_file": case("init", "{T}/afile", frags=("DIR", "afile", "not a directory")),
    "init_under_file": case("init", "{T}/afile/sub", frags=("DIR", "afile is not a directory")),
    "init_empty": case("init", "", frags=("DIR", "empty")),
    "no_command": case(frags=("command",)),
    "unknown_command": case("fly", frags=("'fly'", "invalid choice")),
    # ---- sitl
    "sitl_speed_0": case(*SITL, "--speed", "0", frags=("--speed", "'0'", "(0, 1000]")),
    "sitl_speed_negative": case(*SITL, "--speed", "-1", frags=("--speed", "'-1'")),
    "sitl_speed_nan": case(*SITL, "--speed", "nan", frags=("--speed", "'nan'")),
    "sitl_speed_inf": case(*SITL, "--speed", "inf", frags=("--speed", "'inf'")),
    "sitl_speed_huge": case(*SITL, "--speed", "1e6", frags=("--speed", "'1e6'")),
    "sitl_speed_text": case(*SITL, "--speed", "fast", frags=("--speed", "'fast'")),
    "sitl_speed_and_lockstep": case(*SITL, "--lockstep", "--speed", "2",
                                    frags=("--speed", "not allowed with")),
    "sitl_lockstep_timeout_0": case(*SITL, "--lockstep", "--lockstep-timeout", "0",
                                    frags=("--lockstep-timeout", "'0'")),
    "sitl_lockstep_timeout_neg": case(*SITL, "--lockstep", "--lockstep-timeout", "-2",
                                      frags=("--lockstep-timeout", "'-2'")),
    "sitl_lockstep_timeout_nan": case(*SITL, "--lockstep-timeout", "nan",
                                      frags=("--lockstep-timeout", "'nan'")),
    "sitl_duration_negative": case(*SITL, "--duration", "-1", frags=("--duration", "'-1'")),
    "sitl_duration_nan": case(*SITL, "--duration", "nan", frags=("--duration", "'nan'")),
    "sitl_duration_0": case(*SITL, "--duration", "0", frags=("--duration", "'0'")),
    "sitl_connect_port_70000": case("sitl", "--connect", "udpout:127.0.0.1:70000",
                                    "--duration", "1", frags=("--connect", "70000")),
    "sitl_bind_port_70000": case("sitl", "--bind", "127.0.0.1:70000", "--duration", "1",
                                 frags=("--bind", "70000", "0..65535")),
    "sitl_bind_no_port": case("sitl", "--bind", "127.0.0.1", "--duration", "1",
                              frags=("--bind", "no port")),
    "sitl_bind_empty_host": case("sitl", "--bind", ":14580", "--duration", "1",
                                 frags=("--bind", "host is empty")),
    "sitl_gcs_port_text": case(*SITL, "--gcs", "udpout:127.0.0.1:x", frags=("--gcs", "'x'")),
    "sitl_gcs_port_0": case(*SITL, "--gcs", "udpout:127.0.0.1:0", frags=("--gcs", "port 0")),
    "sitl_mcast": case("sitl", "--connect", "mcast:239.0.0.1:14550", "--duration", "1",
                       frags=("--connect", "mcast:", "loopback guard")),
    "sitl_wss": case(*SITL, "--gcs", "wss://example.com", frags=("--gcs", "wss:")),
    "sitl_not_loopback": case("sitl", "--connect", "udpout:192.0.2.7:14540", "--bind", "none",
                              "--duration", "1", frags=("--connect", "192.0.2.7",
                                                        "not a loopback address")),
    "sitl_log_under_file": case(*SITL, "--log", "{T}/afile/truth.csv",
                                frags=("--log", "afile exists and is not a directory")),
    "sitl_log_directory": case(*SITL, "--log", "{T}/adir", frags=("--log", "is a directory")),
    "sitl_log_fifo": case(*SITL, "--log", "{T}/fifo", frags=("--log", "FIFO")),
    "sitl_log_proc": case(*SITL, "--log", "/proc/version/truth.csv", frags=("--log", "/proc")),
    "sitl_key_fifo": case(*SITL, "--signing-key-file", "{T}/fifo", frags=("fifo", "FIFO")),
    "sitl_autopilot_unknown": case(*SITL, "--autopilot", "inav", frags=("--autopilot", "inav")),
    # ---- simulate
    "simulate_duration_0": case(*SIM, "--duration", "0", frags=("--duration", "'0'")),
    "simulate_duration_negative": case(*SIM, "--duration", "-1", frags=("--duration", "'-1'")),
    "simulate_duration_nan": case(*SIM, "--duration", "nan", frags=("--duration", "'nan'")),
    "simulate_duration_huge": case(*SIM, "--duration", "1e12", frags=("--duration", "86400")),
    "simulate_log_rate_0": case(*SIM, "--log-rate-hz", "0", frags=("--log-rate-hz", "'0'")),
    "simulate_log_rate_negative": case(*SIM, "--log-rate-hz", "-5", frags=("--log-rate-hz",)),
    "simulate_log_rate_nan": case(*SIM, "--log-rate-hz", "nan", frags=("--log-rate-hz",)),
    "simulate_out_under_file": case("simulate", MISSION, "--plant", PLANT, "--out",
                                    "{T}/afile/sim", frags=("--out", "afile is not a")),
    "simulate_out_proc": case("simulate", MISSION, "--plant", PLANT, "--out", "/proc/version/x",
                              frags=("--out", "/proc/version")),
    "simulate_no_plant": case("simulate", MISSION, "--out", "{T}/sim", frags=("--plant",)),
    # ---- demo, repro
    "demo_out_is_file": case("demo", "--out", "{T}/afile", frags=("--out", "not a directory")),
    "demo_out_proc": case("demo", "--out", "/proc/version/x", frags=("--out", "/proc/version")),
    "demo_mission_directory": case("demo", "--out", "{T}/d", "--mission", "{T}/adir",
                                   frags=("adir", "directory")),
    "repro_out_is_file": case("repro", "--out", "{T}/afile", frags=("--out", "not a directory")),
    "repro_out_under_file": case("repro", "--out", "{T}/afile/r", frags=("--out", "afile is")),
    # ---- netem
    "netem_stats_directory": case(*NETEM, "--stats", "{T}/adir",
                                  frags=("--stats", "adir", "is a directory")),
    "netem_stats_under_file": case(*NETEM, "--stats", "{T}/afile/s.json",
                                   frags=("--stats", "s.json", "Not a directory")),
    "netem_stats_fifo": case(*NETEM, "--stats", "{T}/fifo", frags=("--stats", "FIFO")),
    "netem_stats_proc": case(*NETEM, "--stats", "/proc/version/s.json", frags=("--stats",)),
    "netem_not_loopback": case("netem", "--listen", "0.0.0.0:14540", "--forward",
                               "127.0.0.1:14541", frags=("listen", "0.0.0.0", "loopback")),
    "netem_port_70000": case("netem", "--listen", "127.0.0.1:70000", "--forward",
                             "127.0.0.1:14541", frags=("listen", "70000", "1..65535")),
    "netem_loss_2": case(*NETEM, "--loss", "2", frags=("loss", "2", "[0, 1]")),
    "netem_duration_nan": case("netem", "--listen", "127.0.0.1:14540", "--forward",
                               "127.0.0.1:14541", "--duration", "nan",
                               frags=("duration", "nan")),
    "netem_seed_text": case(*NETEM, "--seed", "x", frags=("--seed", "'x'")),
    "netem_no_args": case("netem", frags=("--listen", "--forward")),
    # ---- plot
    "plot_missing": case("plot", "{T}/nope", frags=("DIR", "nope", "does not exist")),
    "plot_file": case("plot", "{T}/afile", frags=("DIR", "afile", "not a directory")),
    "plot_fifo_csv": case("plot", "{T}/fifodir", frags=("flight.csv", "not a regular file")),
    "plot_no_columns": case("plot", "{T}/plotdir", frags=("flight.csv", "no column")),
    "plot_no_flight": case("plot", "{T}/adir", frags=("adir", "no flight.csv")),
    # ---- hostile config files through the CLI (link URL, key file, truth log)
    "mission_url_port_70000": Case(_mission({"link.url": "udpin:127.0.0.1:70000"},
                                            ["run", "{M}", "--out", "{T}/o", "--quiet"]),
                                   ("m.yaml", "link.url", "70000")),
    "mission_url_mcast": Case(_mission({"link.url": "mcast:239.0.0.1:14550"},
                                       ["run", "{M}", "--out", "{T}/o", "--quiet"]),
                              ("m.yaml", "link.url", "mcast:")),
    "mission_url_program": Case(_mission({"link.url": "/bin/sh"},
                                         ["run", "{M}", "--out", "{T}/o", "--quiet"]),
                                ("m.yaml", "link.url", "/bin/sh", "regular file")),
    "mission_key_missing": Case(_mission({"link.signing_key_file": "nope.key"},
                                         ["run", "{M}", "--connect", OK_URL, "--out", "{T}/o"]),
                                ("m.yaml", "link.signing_key_file", "nope.key", "not found")),
    "mission_key_fifo": Case(_mission({"link.signing_key_file": "fifo"},
                                      ["run", "{M}", "--connect", OK_URL, "--out", "{T}/o"]),
                             ("link.signing_key_file", "fifo", "FIFO")),
    "mission_key_empty": Case(_mission({"link.signing_key_file": ""},
                                       ["run", "{M}", "--connect", OK_URL, "--out", "{T}/o"]),
                              ("link.signing_key_file", "''")),
    "mission_url_not_a_string": Case(_mission({"link.url": [1, 2]}, ["check", "{M}"]),
                                     ("m.yaml", "link.url")),
    "mission_duration_nan_simulate": Case(
        _mission({"duration_s": float("nan")},
                 ["simulate", "{M}", "--plant", PLANT, "--out", "{T}/o"]),
        ("m.yaml", "duration_s")),
    "plant_truth_log_under_file": Case(_plant_truth_under_file,
                                       ("plant.yaml", "truth_log.path", "afile")),
}


def run_cli(args: list[str]) -> tuple[subprocess.CompletedProcess[str], float]:
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "offboard_lab.cli", *args], timeout=30,
                       stdin=subprocess.DEVNULL, capture_output=True, text=True,
                       encoding="utf-8", errors="replace", cwd=ROOT)
    return p, time.monotonic() - t0


def test_table_is_large_enough() -> None:
    cli_level = [k for k in CASES if not k.startswith(("mission_", "plant_"))]
    assert len(cli_level) >= 40
    commands = {CASES[k].build(Path("/nonexistent"))[0] for k in cli_level
                if k not in ("run_out_unwritable", "no_command")}
    assert commands >= {"run", "check", "sitl", "simulate", "demo", "repro", "netem", "plot",
                        "init"}


@pytest.mark.parametrize("name", list(CASES))
def test_hostile_command_line(tmp_path: Path, name: str) -> None:
    _files(tmp_path)
    args = CASES[name].build(tmp_path)
    p, dt = run_cli(args)
    err = p.stderr
    lines = err.strip().splitlines()
    assert p.returncode == 2, (args, p.returncode, err[-2000:], p.stdout[-2000:])
    assert "Traceback" not in err, err[-3000:]
    assert len(lines) == 1, (args, err[-2000:])
    line = lines[-1]
    assert LAST_LINE.match(line), line
    for frag in CASES[name].frags:
        assert frag in line, (frag, line)
    assert len(line) < 1500, line
    assert dt < CASE_SECONDS, f"{name}: {dt:.1f} s"
    # nothing flew: no flight log, no summary
    assert not list(tmp_path.rglob("summary.json")), list(tmp_path.rglob("*"))
