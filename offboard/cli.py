"""``offboard`` on the vehicle: fly a mission (``run``), check it (``check``), copy the
bundled example configs for editing (``init``).

This is the companion app's own CLI: it imports nothing of ``sitl`` or ``offboard_lab``.
The full ``offboard`` console script (:mod:`offboard_lab.cli`) adds the SITL, the demo,
the offline simulator, the plots and the fault relay around the same commands;
``python -m offboard`` runs this one alone.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
from importlib import resources
from pathlib import Path
from typing import Any

from offboard.config import ConfigError

EXIT_OK = 0
EXIT_FAIL = 1
EXIT_CONFIG = 2


def configs_dir() -> Path:
    """The bundled example configs (package data: ``missions/``, ``plants/``)."""
    return Path(str(resources.files("offboard") / "configs"))


def _nonneg_ms(text: str) -> float:
    """argparse type: a finite number of milliseconds, 0 or more."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(v) and 0.0 <= v <= 1000.0):
        raise argparse.ArgumentTypeError(f"{text!r}: allowed 0 to 1000 ms")
    return v


def _url_host(url: str | None) -> str | None:
    """The host of a network URL (udpin:/udpout:/tcp:/tcpin: or HOST:PORT), else None."""
    if not url or url in ("none",):
        return None
    parts = url.split(":")
    if len(parts) == 3 and parts[0] in ("udp", "udpin", "udpout", "udpbcast", "tcp", "tcpin"):
        return parts[1]
    if len(parts) == 2 and parts[1].isdigit():
        return parts[0]
    return None


def _read_key(path: str) -> bytes:
    """A MAVLink 2 signing key file: 32 raw bytes, or 64 hex characters."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(path, "<file>", path, f"cannot be read ({exc.strerror})") from None
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            pass
    if len(data) == 32:
        return data
    raise ConfigError(path, "<signing key>", f"{len(data)} bytes",
                      "must be 32 raw bytes or 64 hex characters")


def cmd_check(a: argparse.Namespace, plant_thrust_max_n: float | None = None) -> int:
    """The pre-flight check that ``run`` does before arming."""
    from offboard.config import load_mission
    from offboard.preflight import check

    mission = load_mission(a.mission)
    report = check(mission, plant_thrust_max_n)
    print(report.format())
    return EXIT_OK if report.ok else EXIT_CONFIG


def cmd_run(a: argparse.Namespace) -> int:
    """Fly a mission over MAVLink against any vehicle."""
    from offboard.config import load_mission
    from offboard.runtime.runner import Runner, RunOptions

    mission = load_mission(a.mission)
    key = _read_key(a.signing_key_file) if a.signing_key_file else None
    opts = RunOptions(url=a.connect, out_dir=a.out, lockstep=a.lockstep,
                      status_line=not a.quiet, signing_key=key,
                      busy_poll_s=None if a.busy_poll_ms is None else a.busy_poll_ms / 1000.0)
    return Runner(mission, opts).run()


def cmd_init(a: argparse.Namespace) -> int:
    """Copy the bundled example missions and plants into DIR for editing."""
    dest = Path(a.dir)
    if dest.exists() and not dest.is_dir():
        print(f"error: {dest}: exists and is not a directory", file=sys.stderr)
        return EXIT_CONFIG
    src = configs_dir()
    copied = []
    for sub in ("missions", "plants"):
        (dest / sub).mkdir(parents=True, exist_ok=True)
        for f in sorted((src / sub).glob("*.yaml")):
            target = dest / sub / f.name
            if target.exists() and not a.force:
                print(f"skipped {target} (exists; --force overwrites)")
                continue
            shutil.copyfile(f, target)
            copied.append(target)
    for t in copied:
        print(t)
    print(f"offboard init: {len(copied)} files in {dest}/ (try: offboard check "
          f"{dest / 'missions' / 'demo.yaml'})")
    return EXIT_OK


def add_vehicle_commands(sub: Any) -> dict[str, argparse.ArgumentParser]:
    """Register ``check``, ``run`` and ``init`` on a subparsers object; returns them."""
    c = sub.add_parser("check", help="validate a mission and run its pre-flight check")
    c.add_argument("mission", help="mission YAML")
    c.set_defaults(func=cmd_check)

    u = sub.add_parser("run", help="fly a mission over MAVLink (SITL, autopilot SITL, hardware)")
    u.add_argument("mission", help="mission YAML")
    u.add_argument("--connect", default=None,
                   help="pymavlink URL (default: the mission's link.url, "
                        "udpin:127.0.0.1:14540); serial: /dev/ttyACM0,921600")
    u.add_argument("--out", default="out/run", help="output directory (default out/run)")
    u.add_argument("--lockstep", action="store_true",
                   help="answer every state (for a SITL running --lockstep)")
    u.add_argument("--busy-poll-ms", type=_nonneg_ms, default=None, metavar="MS",
                   help="lockstep: spin this long for the next state before blocking "
                        "(default 2 on two or more CPUs, else 0)")
    u.add_argument("--signing-key-file", default=None, help="MAVLink 2 signing key")
    u.add_argument("--quiet", action="store_true", help="no status line")
    u.set_defaults(func=cmd_run)

    i = sub.add_parser("init", help="copy the bundled example missions and plants into DIR")
    i.add_argument("dir", help="directory to create (missions/ and plants/ inside)")
    i.add_argument("--force", action="store_true", help="overwrite files that exist")
    i.set_defaults(func=cmd_init)
    return {"check": c, "run": u, "init": i}


def run_parsed(args: argparse.Namespace) -> int:
    """Run a parsed command: a config error is one line and exit 2, Ctrl-C exit 130."""
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        return 130


def main(argv: list[str] | None = None) -> int:
    """Entry point of the vehicle-only CLI (``python -m offboard``)."""
    p = argparse.ArgumentParser(prog="offboard", description=__doc__)
    add_vehicle_commands(p.add_subparsers(dest="command", required=True))
    return run_parsed(p.parse_args(sys.argv[1:] if argv is None else list(argv)))


if __name__ == "__main__":
    sys.exit(main())
