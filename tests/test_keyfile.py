"""The signing key file (:func:`offboard.link.keyfile.read_signing_key`) and its use by
``offboard run`` from the mission's ``link.signing_key_file``.

* Formats: 32 raw bytes, 64 hex characters with or without a trailing newline; any other
  length or content is refused in one line.
* Looked at before it is read: a directory, a FIFO, a device, a file over 1 KiB are
  refused without being opened (a FIFO returns at once, /dev/zero is not read).
* A key file that group or others may access is used, with a one-line warning.
* ``offboard run`` with a mission whose ``link.signing_key_file`` (relative to the
  mission's directory) names the key of a signed SITL completes the flight: an unsigned
  app cannot even arm against a signed SITL, so completion proves the key was used.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from sitl_helpers import SitlProcess, free_udp_ports
from test_signing import KEY, write_key

from offboard.config import ConfigError
from offboard.link.keyfile import MAX_KEY_FILE_BYTES, read_signing_key

ROOT = Path(__file__).resolve().parent.parent
DEMO_MISSION = ROOT / "configs" / "missions" / "demo.yaml"


def private(path: Path, data: bytes | None = None) -> Path:
    """``path`` (written with ``data`` if given) readable by its owner alone."""
    if data is not None:
        path.write_bytes(data)
    path.chmod(0o600)
    return path


def refusal(path: str | Path) -> str:
    with pytest.raises(ConfigError) as e:
        read_signing_key(path, warn=lambda s: None)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


@pytest.fixture
def no_open(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """Record every os.open / builtins.open: a refused file must not be opened."""
    calls: list[Any] = []
    real_os_open = os.open

    def spy(path: Any, *a: Any, **k: Any) -> int:
        calls.append(path)
        return real_os_open(path, *a, **k)

    monkeypatch.setattr(os, "open", spy)
    return calls


def test_raw_key(tmp_path: Path) -> None:
    assert read_signing_key(private(write_key(tmp_path / "raw.key"))) == KEY


def test_hex_key(tmp_path: Path) -> None:
    f = private(tmp_path / "hex.key", KEY.hex().encode())
    assert read_signing_key(f) == KEY
    f.write_bytes(KEY.hex().upper().encode())
    assert read_signing_key(f) == KEY


def test_hex_key_with_newline(tmp_path: Path) -> None:
    assert read_signing_key(private(write_key(tmp_path / "hex.key", hex_text=True))) == KEY
    f = private(tmp_path / "crlf.key", KEY.hex().encode() + b"\r\n")
    assert read_signing_key(f) == KEY


@pytest.mark.parametrize("data", [b"", KEY[:31], KEY + b"\x00", KEY.hex()[:62].encode(),
                                  KEY.hex().encode() + b"00", b"zz" * 32,
                                  b" a" * 32, b"\n" * 64])
def test_wrong_length_or_content(tmp_path: Path, data: bytes) -> None:
    f = private(tmp_path / "bad.key", data)
    msg = refusal(f)
    assert str(f) in msg and f"{len(data)} bytes" in msg and "32 raw bytes" in msg


def test_missing(tmp_path: Path) -> None:
    assert "file not found" in refusal(tmp_path / "missing.key")


def test_directory(tmp_path: Path, no_open: list[Any]) -> None:
    msg = refusal(tmp_path)
    assert "is a directory" in msg and "not read" in msg
    assert no_open == []


def test_fifo_returns_at_once(tmp_path: Path, no_open: list[Any]) -> None:
    fifo = tmp_path / "key.fifo"
    os.mkfifo(fifo)
    out: list[str] = []
    t0 = time.monotonic()
    th = threading.Thread(target=lambda: out.append(refusal(fifo)), daemon=True)
    th.start()
    th.join(5.0)
    if th.is_alive():  # unblock the reader so that the test process can end
        fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
        os.close(fd)
        pytest.fail("reading a FIFO key file blocked")
    assert time.monotonic() - t0 < 1.0
    assert out and "FIFO" in out[0]
    assert no_open == []


def test_dev_zero(no_open: list[Any]) -> None:
    msg = refusal("/dev/zero")
    assert "/dev/zero" in msg and "a device" in msg
    assert no_open == []


def test_larger_than_1_kib(tmp_path: Path, no_open: list[Any]) -> None:
    f = private(tmp_path / "big.key", KEY.hex().encode() + b"\n" + b" " * MAX_KEY_FILE_BYTES)
    msg = refusal(f)
    assert f"{f.stat().st_size} bytes" in msg and "larger than 1024 bytes" in msg
    assert no_open == []
    # 1 KiB exactly is looked at (and refused for its content, not its size)
    f.write_bytes(b"x" * MAX_KEY_FILE_BYTES)
    assert "larger than" not in refusal(f)


def test_group_or_world_readable_warns(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    f = write_key(tmp_path / "open.key", hex_text=True)
    for mode in (0o644, 0o640, 0o604, 0o660):
        f.chmod(mode)
        seen: list[str] = []
        assert read_signing_key(f, warn=seen.append) == KEY  # used all the same
        assert len(seen) == 1 and seen[0].startswith("warning: ") and str(f) in seen[0]
        assert f"{mode:04o}" in seen[0] and KEY.hex() not in seen[0]
    # the default warning is one line on stderr
    assert read_signing_key(f) == KEY
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning: ") and "chmod 600" in err[0]
    # a private key file: no warning
    f.chmod(0o600)
    seen = []
    assert read_signing_key(f, warn=seen.append) == KEY and seen == []


# ---------------------------------------------------------------------------- a flight
@pytest.mark.slow
def test_run_signs_with_the_missions_key_file(tmp_path: Path) -> None:
    """A signed SITL (child process, lockstep) and ``offboard run`` whose only key is the
    mission's ``link.signing_key_file`` (a path relative to the mission file)."""
    mission_dir = tmp_path / "mission"
    mission_dir.mkdir()
    private(write_key(mission_dir / "app.key", hex_text=True))
    d = yaml.safe_load(DEMO_MISSION.read_text())
    d["duration_s"] = 6.0
    d.setdefault("link", {})["signing_key_file"] = "app.key"
    mission = mission_dir / "m.yaml"
    mission.write_text(yaml.safe_dump(d))
    sitl_key = private(write_key(tmp_path / "sitl.key"))
    (app_port,) = free_udp_ports(1)
    sitl = SitlProcess(tmp_path, autopilot="px4", lockstep=True, lockstep_timeout=0.5,
                       duration=300.0, extra=("--signing-key-file", str(sitl_key)),
                       mavsdk_port=app_port)
    out = tmp_path / "out"
    try:
        p = subprocess.run([sys.executable, "-m", "offboard_lab.cli", "run", str(mission),
                            "--connect", f"udpin:127.0.0.1:{app_port}", "--lockstep",
                            "--out", str(out), "--quiet"], cwd=tmp_path,
                           stdin=subprocess.DEVNULL, capture_output=True, text=True,
                           timeout=180)
    finally:
        sitl.stop()
    sitl_err = sitl.stderr_path.read_text()
    summary = json.loads((out / "summary.json").read_text())
    assert p.returncode == 0, (p.returncode, p.stderr[-2000:], summary.get("exit_reason"),
                               sitl_err[-1500:])
    assert summary["exit_reason"].startswith("completed"), summary["exit_reason"]
    # it said which key file it used, and never the key
    used = str(mission_dir / "app.key")
    assert f"signing with the key in {used}" in p.stderr
    assert "link.signing_key_file" in p.stderr
    for text in (p.stdout, p.stderr):
        assert KEY.hex() not in text and KEY.hex().upper() not in text
    assert "signing with the key in" in sitl_err
    # the SITL rejected nothing of the app's: every frame was signed with its key
    assert "unsigned rejected 0, bad signature 0" in sitl_err, sitl_err[-1500:]
