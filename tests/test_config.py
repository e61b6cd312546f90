"""Config validation: every bad value is one clear message and exit code 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from offboard.config import ConfigError, load_mission
from offboard_lab.cli import main
from sitl.plantconfig import load_plant

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
MISSION = CONFIGS / "missions" / "paper_case_i.yaml"
PLANT = CONFIGS / "plants" / "paper.yaml"


def _edit(src: Path, edits: dict[str, Any]) -> dict[str, Any]:
    d = yaml.safe_load(src.read_text())
    for k, v in edits.items():
        node = d
        *path, last = k.split(".")
        for p in path:
            node = node.setdefault(p, {})
        if v is _DELETE:
            node.pop(last, None)
        else:
            node[last] = v
    return d


_DELETE = object()

# (edits, key named in the message, a fragment of the explanation)
MISSION_CASES = [
    ({"controller.k1": -1.0}, "controller.k1", "(0, 1000]"),
    ({"controller.k2": "three"}, "controller.k2", "a number"),
    ({"controller.sigma_max": 0.0}, "controller.sigma_max", "(0, 1000]"),
    ({"controller.delta": 0.8}, "controller.delta", "no"),
    ({"controller.rate_hz": 0}, "controller.rate_hz", "[1, 10000]"),
    ({"controller.output": "torq"}, "controller.output", "did you mean 'torque'"),
    ({"controller.rate_output.latency_compensation": "on"},
     "controller.rate_output.latency_compensation", "one of"),
    ({"controller.rate_output.latency_s": 0.5}, "controller.rate_output.latency_s",
     "[0, 0.2] s"),
    ({"controller.gainz": {"k1": 1}}, "controller.gainz", "unknown key"),
    ({"controller.k_1": 5.0}, "controller.k_1", "did you mean 'k1'"),
    ({"vehicle.m_min_kg": -0.1}, "vehicle.m_min_kg", "(0, 10000] kg"),
    ({"vehicle.m_min_kg": 0.3}, "vehicle.m_max_kg", "must be > vehicle.m_min_kg"),
    ({"controller.initial.m_hat_kg": 0.5}, "controller.initial.m_hat_kg", "[0.1, 0.3]"),
    ({"controller.initial.b_hat_m_s2": [0, 0, 2.0]}, "controller.initial.b_hat_m_s2[2]",
     "[-bbar, bbar]"),
    ({"controller.adaptation.lambda1": [0.1, 0.1]}, "controller.adaptation.lambda1",
     "a list of 3 numbers"),
    ({"controller.adaptation.gamma1": float("nan")}, "controller.adaptation.gamma1", "[0, "),
    ({"duration_s": -5}, "duration_s", "(0, 86400] s"),
    ({"trajectory": _DELETE}, "trajectory", "is required"),
    ({"trajectory": {"type": "spiral"}}, "trajectory.type", "one of"),
    ({"trajectory": {"type": "hover"}}, "trajectory.pos_ned_m", "is required"),
    ({"trajectory": {"type": "polynomial", "waypoints_ned_m": [[0, 0, 0], [1, ".inf", 0]],
                     "times_s": [0, 1]}}, "trajectory.waypoints_ned_m[1][1]", "finite"),
    ({"trajectory": {"type": "polynomial", "waypoints_ned_m": [[0, 0, 0], [1, 1, 0]],
                     "times_s": [0, 0]}}, "trajectory.times_s", "strictly increasing"),
    ({"trajectory": {"type": "polynomial", "waypoints_ned_m": [[0, 0, 0], [1, 1, 0]],
                     "times_s": [0]}}, "trajectory.times_s", "one time per waypoint"),
    ({"trajectory": {"type": "circle", "center_ned_m": [0, 0, -1], "radius_m": 0,
                     "omega_rad_s": 1}}, "trajectory.radius_m", "(0, 1000] m"),
    ({"controller.projection.eps_delta": 5.0}, "controller.projection.eps_delta", "1/m_max"),
    ({"controller.yaw.mode": "spin"}, "controller.yaw.mode", "one of"),
    ({"controller.adaptive": "yes"}, "controller.adaptive", "true or false"),
]

PLANT_CASES = [
    ({"mass_kg": -0.2}, "mass_kg", "(0, 10000] kg"),
    ({"mass_kg": _DELETE}, "mass_kg", "is required"),
    ({"j_kg_m2": [1e-3, 1e-3]}, "j_kg_m2", "a list of 3 numbers"),
    ({"masss_kg": 0.2}, "masss_kg", "did you mean 'mass_kg'"),
    ({"physics_rate_hz": 0}, "physics_rate_hz", "[10, 100000] Hz"),
    ({"actuators.motor_tau_s": -0.01}, "actuators.motor_tau_s", "[0, 1] s"),
    ({"actuators.thrust_min_n": 5.0, "actuators.thrust_max_n": 4.0}, "actuators.thrust_min_n",
     "must be <"),
    ({"events": [{"t_s": 5.0}]}, "events[0]", "exactly one of"),
    ({"events": [{"t_s": 5.0, "mass_kg": -1}]}, "events[0].mass_kg", "(0, 10000] kg"),
    ({"events": [{"t_s": 5.0, "gust_m_s2": [1, 0, 0]}]}, "events[0].duration_s", "is required"),
    ({"initial.euler_rad": [0, 0, 7]}, "initial.euler_rad[2]", "rad"),
]


@pytest.mark.parametrize(("edits", "key", "why"), MISSION_CASES)
def test_bad_mission(tmp_path: Path, edits: dict, key: str, why: str) -> None:
    f = tmp_path / "bad_mission.yaml"
    f.write_text(yaml.safe_dump(_edit(MISSION, edits)))
    with pytest.raises(ConfigError) as ei:
        load_mission(f)
    msg = str(ei.value)
    assert str(f) in msg and f"{key} = " in msg and why in msg, msg


@pytest.mark.parametrize(("edits", "key", "why"), PLANT_CASES)
def test_bad_plant(tmp_path: Path, edits: dict, key: str, why: str) -> None:
    f = tmp_path / "bad_plant.yaml"
    f.write_text(yaml.safe_dump(_edit(PLANT, edits)))
    with pytest.raises(ConfigError) as ei:
        load_plant(f)
    msg = str(ei.value)
    assert str(f) in msg and f"{key} = " in msg and why in msg, msg


def test_yaml_syntax_error_names_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    f = tmp_path / "broken.yaml"
    f.write_text("name: x\ncontroller: {k1: [1, 2\n")
    rc = main(["simulate", str(f), "--plant", str(PLANT), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "broken.yaml" in err and "not valid YAML" in err and "line" in err
    assert len(err.strip().splitlines()) == 1


def test_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = main(["simulate", str(tmp_path / "nope.yaml"), "--plant", str(PLANT), "--out",
               str(tmp_path / "o")])
    assert rc == 2 and "file not found" in capsys.readouterr().err


def test_cli_exit_code_2_without_traceback(tmp_path: Path) -> None:
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(_edit(MISSION, {"controller.delta": 0.9})))
    p = subprocess.run([sys.executable, "-m", "offboard_lab.cli", "simulate", str(f), "--plant",
                        str(PLANT), "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert "controller.delta = 0.9" in p.stderr and "zeta * sigma_max = 0.75" in p.stderr


def test_bundled_configs_all_load() -> None:
    for f in sorted((CONFIGS / "missions").glob("*.yaml")):
        load_mission(f)
    for f in sorted((CONFIGS / "plants").glob("*.yaml")):
        load_plant(f)


def test_simulate_cli_writes_log_and_summary(tmp_path: Path) -> None:
    out = tmp_path / "run"
    f = tmp_path / "short.yaml"
    f.write_text(yaml.safe_dump(_edit(MISSION, {"duration_s": 12.0, "controller.rate_hz": 250})))
    p = subprocess.run([sys.executable, "-m", "offboard_lab.cli", "simulate", str(f), "--plant",
                        str(CONFIGS / "plants" / "paper_cargo.yaml"), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    import json

    from offboard.log import read_csv

    cols = read_csv(out / "flight.csv")
    for c in ("t_s", "x_m", "y_m", "z_m", "xd_m", "yd_m", "zd_m", "err_m", "thrust_n",
              "m_hat_kg", "m_true_kg"):
        assert c in cols and len(cols[c]) == 12 * 250 + 1
    s = json.loads((out / "summary.json").read_text())
    for k in ("duration_s", "controller_rate_hz", "output", "ss_mean_err_m", "ss_max_err_m",
              "max_err_m", "t_conv_s", "max_thrust_n", "min_thrust_n", "thrust_bound_paper_n",
              "thrust_bound_rigorous_n", "thrust_clips", "m_hat_final_kg", "m_true_final_kg",
              "exit_reason"):
        assert k in s
    assert s["controller_rate_hz"] == 250 and s["output"] == "torque"
    assert s["exit_reason"] == "completed"


@pytest.mark.parametrize(("edits", "key", "why"), MISSION_CASES)
def test_bad_mission_cli_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture, edits: dict,
                                key: str, why: str) -> None:
    """The same table through the CLI: exit code 2, one line, no traceback."""
    f = tmp_path / "bad_mission.yaml"
    f.write_text(yaml.safe_dump(_edit(MISSION, edits)))
    for argv in (["check", str(f)], ["run", str(f), "--out", str(tmp_path / "o")]):
        rc = main(argv)
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1, err
        assert err.startswith("error: ") and str(f) in err and key in err and why in err


@pytest.mark.parametrize(("edits", "key", "why"), PLANT_CASES)
def test_bad_plant_cli_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture, edits: dict,
                              key: str, why: str) -> None:
    f = tmp_path / "bad_plant.yaml"
    f.write_text(yaml.safe_dump(_edit(PLANT, edits)))
    for argv in (["sitl", "--plant", str(f), "--duration", "1"],
                 ["check", str(MISSION), "--plant", str(f)]):
        rc = main(argv)
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1, err
        assert str(f) in err and key in err and why in err


SITL_PLANT_CASES = [
    ({"actuators.thrust_max_n": None}, "actuators.thrust_max_n", "required for the MAVLink"),
    ({"autopilot.params": {"COM_OF_LOSS_TT": 1.0}}, "autopilot.params.COM_OF_LOSS_TT",
     "did you mean 'COM_OF_LOSS_T'"),
    ({"autopilot.params": {"COM_OF_LOSS_T": -3}}, "autopilot.params.COM_OF_LOSS_T", "[0, 60]"),
    ({"autopilot.version": "1.13"}, "autopilot.version", "MAJOR.MINOR.PATCH"),
    ({"autopilot.dialect": "inav"}, "autopilot.dialect", "one of 'px4', 'ardupilot'"),
]


@pytest.mark.parametrize(("edits", "key", "why"), SITL_PLANT_CASES)
def test_bad_sitl_plant(tmp_path: Path, capsys: pytest.CaptureFixture, edits: dict, key: str,
                        why: str) -> None:
    f = tmp_path / "bad_sitl_plant.yaml"
    f.write_text(yaml.safe_dump(_edit(CONFIGS / "plants" / "demo.yaml", edits)))
    rc = main(["sitl", "--plant", str(f), "--duration", "1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert str(f) in err and key in err and why in err


def test_thrust_bound_above_vehicle_refused_with_numbers(capsys: pytest.CaptureFixture) -> None:
    rc = main(["check", str(CONFIGS / "missions" / "refuse_thrust.yaml")])
    out = capsys.readouterr().out
    assert rc == 2
    assert "verdict: REFUSED" in out or "REFUSED" in out
    assert "rigorous" in out and " N" in out


def test_sampling_limit_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    f = tmp_path / "fast_delta.yaml"
    f.write_text(yaml.safe_dump(_edit(MISSION, {"controller.delta": 0.01,
                                                "controller.rate_hz": 250})))
    rc = main(["check", str(f)])
    out = capsys.readouterr().out
    assert rc == 2 and "0.69 g / f_c" in out


@pytest.mark.parametrize("url", ["/dev/ttyNOPE_offboard,57600", "tcp:127.0.0.1:1"])
def test_unreachable_url(tmp_path: Path, capsys: pytest.CaptureFixture, url: str) -> None:
    rc = main(["run", str(MISSION), "--connect", url, "--out", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and url.split(",")[0] in err and "Traceback" not in err


def test_port_in_use(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        rc = main(["run", str(MISSION), "--connect", f"udpin:127.0.0.1:{port}", "--out",
                   str(tmp_path), "--quiet"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and str(port) in err and "in use" in err.lower(), err
        rc = main(["sitl", "--bind", f"127.0.0.1:{port}", "--duration", "1", "--quiet"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and str(port) in err, err


@pytest.mark.parametrize("argv", [["--connect", "udpin:0.0.0.0:14999"],
                                  ["--gcs", "udpout:192.0.2.1:14550"],
                                  ["--bind", "0.0.0.0:14581"]])
def test_sitl_refuses_non_loopback(capsys: pytest.CaptureFixture, argv: list[str]) -> None:
    """The SITL binds loopback unless told otherwise (--allow-remote)."""
    rc = main(["sitl", *argv, "--duration", "1", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "not a loopback address" in err and "--allow-remote" in err
