"""``offboard`` on the vehicle: fly a mission (``run``), check it (``check``), copy the
bundled example configs for editing (``init``).

This is the companion app's own CLI: it imports nothing of ``sitl`` or ``offboard_lab``.
The full ``offboard`` console script (:mod:`offboard_lab.cli`) adds the SITL, the demo,
the offline simulator, the plots and the fault relay around the same commands;
``python -m offboard`` runs this one alone.

A bad input is one line on stderr and exit code 2, before anything connects or flies:
argparse's errors (:class:`Parser`: ``PROG: error: argument --X: ...``, one line), config
errors (:class:`~offboard.config.ConfigError`) and the checks of the arguments that
argparse cannot make alone (:class:`UsageError`: ``error: --out '...': ...``). The
argument checks are here for both CLIs: :func:`parse_link_url` (pymavlink URLs),
:func:`host_port`, :func:`number_in`, :func:`check_out_dir`, :func:`check_out_file`.
"""

from __future__ import annotations

import argparse
import ipaddress
import math
import os
import re
import shutil
import stat
import sys
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, NoReturn

from offboard.config import ConfigError
from offboard.link.keyfile import read_signing_key

EXIT_OK = 0
EXIT_FAIL = 1
EXIT_CONFIG = 2


def configs_dir() -> Path:
    """The bundled example configs (package data: ``missions/``, ``plants/``)."""
    return Path(str(resources.files("offboard") / "configs"))


# ---------------------------------------------------------------------------- errors
class Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``PROG: error: MESSAGE (see PROG --help)``, exit 2)
    instead of the usage block; its subcommand parsers are of this class too."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_CONFIG, f"{self.prog}: error: {_one_line(message)} "
                               f"(see {self.prog} --help)\n")


class UsageError(Exception):
    """A command-line value that is not allowed: ``ARG 'VALUE': why / what is allowed``."""

    def __init__(self, what: str, value: Any, why: str) -> None:
        self.what, self.value, self.why = what, value, why
        super().__init__(f"{what} {shown(value)}: {_one_line(why)}")


def shown(value: Any, limit: int = 120) -> str:
    """``repr`` of a value on one line, clipped to about ``limit`` characters."""
    text = str(value)
    r = repr(text)
    return r if len(r) <= limit else f"{r[:limit - 20]}...' ({len(text)} chars)"


def _one_line(text: str) -> str:
    return text if text.isprintable() else text.encode("unicode_escape").decode("ascii")


# ---------------------------------------------------------------------------- numbers
def _nonneg_ms(text: str) -> float:
    """argparse type: a finite number of milliseconds, 0 or more."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{shown(text)} is not a number") from None
    if not (math.isfinite(v) and 0.0 <= v <= 1000.0):
        raise argparse.ArgumentTypeError(f"{shown(text)}: allowed 0 to 1000 ms")
    return v


def number_in(lo: float, hi: float, unit: str = "") -> Callable[[str], float]:
    """argparse type: a finite number in ``(lo, hi]`` (nan, inf and ``lo`` refused)."""
    allowed = f"allowed a number in ({lo:g}, {hi:g}]{' ' + unit if unit else ''}"

    def number(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{shown(text)} is not a number; "
                                             f"{allowed}") from None
        if not (math.isfinite(v) and lo < v <= hi):
            raise argparse.ArgumentTypeError(f"{shown(text)}: {allowed}")
        return v

    return number


# ---------------------------------------------------------------------------- link URLs
NET_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")
# pymavlink schemes the loopback guard does not check: refused by name
REFUSED_SCHEMES = {
    "mcast": "joins a multicast group on every interface",
    "wsserver": "a WebSocket server",
    "ws": "a WebSocket client", "wss": "a WebSocket client",
    "uds": "a Unix socket", "unix": "a Unix socket",
    "csv": "a CSV log, not a link",
}
LOG_SUFFIXES = (".bin", ".px4log", ".log", ".tlog", ".mavlink", ".raw", ".elf")
URL_FORMS = ("udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT, udpbcast:HOST:PORT, "
             "tcp:HOST:PORT, tcpin:HOST:PORT, HOST:PORT, or a serial device /dev/NAME[,BAUD]")
MAX_BAUD = 100_000_000
_LABEL = r"(?!-)[A-Za-z0-9-]{1,63}(?<!-)"
_HOSTNAME = re.compile(rf"{_LABEL}(?:\.{_LABEL})*\.?")


@dataclass(frozen=True)
class LinkUrl:
    """A checked pymavlink URL: a network ``scheme`` with ``host``/``port`` (a bare
    ``HOST:PORT`` is pymavlink's listening ``udp``), or ``scheme == "serial"`` with
    ``device``/``baud``."""

    scheme: str
    host: str | None = None
    port: int | None = None
    device: str | None = None
    baud: int | None = None


def check_host(host: str) -> str:
    """An IPv4 address or a host name, else ValueError saying what is allowed."""
    if not host:
        raise ValueError("the host is empty; allowed an IPv4 address or a host name, "
                         "e.g. 127.0.0.1")
    try:
        return str(ipaddress.IPv4Address(host))
    except ValueError:
        pass
    if ":" in host:
        raise ValueError(f"host {shown(host)}: pymavlink URLs take an IPv4 address or a "
                         f"host name, not IPv6")
    if len(host) > 253 or not _HOSTNAME.fullmatch(host) or re.fullmatch(r"[0-9.]+", host):
        raise ValueError(f"host {shown(host)} is not an IPv4 address or a host name")
    return host


def _port(text: str, lo: int) -> int:
    if not text:
        raise ValueError(f"no port; allowed a port {lo}..65535")
    if not re.fullmatch(r"[0-9]{1,6}", text):
        raise ValueError(f"port {shown(text)} is not a number; allowed {lo}..65535")
    port = int(text)
    if not lo <= port <= 65535:
        raise ValueError(f"port {port} is out of range; allowed {lo}..65535")
    return port


def split_host_port(text: str, lo_port: int = 1) -> tuple[str, int]:
    """``HOST:PORT`` -> ``(host, port)`` checked (ports ``lo_port``..65535), else ValueError."""
    host, sep, port = text.rpartition(":")
    if not sep:
        raise ValueError(f"no port; allowed HOST:PORT with a port {lo_port}..65535")
    return check_host(host), _port(port, lo_port)


def parse_link_url(url: str) -> LinkUrl:
    """Check a pymavlink URL (see :data:`URL_FORMS`); ValueError says what is wrong and
    what is allowed. A serial device must exist and be a character device."""
    if not url:
        raise ValueError(f"empty; allowed {URL_FORMS}")
    if len(url) > 4096 or not url.isprintable() or any(c.isspace() for c in url):
        raise ValueError(f"has spaces, control characters or is too long; allowed {URL_FORMS}")
    if url.startswith("/") or (os.name == "nt" and re.fullmatch(r"COM[0-9]+(,.*)?", url)):
        return _serial(url)
    scheme, sep, rest = url.partition(":")
    low = scheme.lower()
    if sep and low in REFUSED_SCHEMES:
        raise ValueError(f"{low}: is not supported ({REFUSED_SCHEMES[low]}: not checked by "
                         f"the loopback guard); allowed {URL_FORMS}")
    if "," in url:
        raise ValueError("a ,BAUD suffix is for a serial device only (/dev/NAME,BAUD)")
    if sep and low in NET_SCHEMES:
        if scheme != low:
            raise ValueError(f"write the scheme in lower case ({low}:), as pymavlink reads it")
        host, port = split_host_port(rest)
        return LinkUrl(low, host, port)
    if sep and re.fullmatch(r"[0-9]+", rest):  # HOST:PORT: pymavlink's udp: (listening)
        host, port = split_host_port(url)
        return LinkUrl("udp", host, port)
    if sep:
        raise ValueError(f"unknown scheme {shown(scheme + ':')}; allowed {URL_FORMS}")
    raise ValueError(f"is neither a network URL nor an absolute device path; allowed "
                     f"{URL_FORMS}")


def _serial(url: str) -> LinkUrl:
    dev, comma, baud_s = url.rpartition(",") if "," in url else (url, "", "")
    baud = None
    if comma:
        if not re.fullmatch(r"[0-9]{1,9}", baud_s) or not 0 < int(baud_s) <= MAX_BAUD:
            raise ValueError(f"baud {shown(baud_s)}: allowed a positive integer up to "
                             f"{MAX_BAUD}, e.g. /dev/ttyACM0,921600")
        baud = int(baud_s)
    if not dev or "," in dev:
        raise ValueError("allowed one device and one ,BAUD: /dev/NAME[,BAUD]")
    if ":" in dev:
        raise ValueError(f"device {shown(dev)} has a ':', which pymavlink takes for "
                         f"HOST:PORT; use its /dev/ttyUSB* or /dev/ttyACM* name")
    if dev.lower().endswith(LOG_SUFFIXES):
        raise ValueError(f"{shown(dev)} is a log or program name, not a serial device")
    if os.name == "nt" and not dev.startswith("/"):
        return LinkUrl("serial", device=dev, baud=baud)
    try:
        st = os.stat(dev)
    except FileNotFoundError:
        raise ValueError(f"serial device {dev} does not exist") from None
    except OSError as exc:
        raise ValueError(f"serial device {dev}: {exc.strerror or exc}") from None
    if not stat.S_ISCHR(st.st_mode):
        kind = ("a directory" if stat.S_ISDIR(st.st_mode)
                else "a regular file (pymavlink would replay it as a log, or run it)"
                if stat.S_ISREG(st.st_mode) else "not a character device")
        raise ValueError(f"{dev} is {kind}; allowed a serial device /dev/NAME[,BAUD]")
    return LinkUrl("serial", device=dev, baud=baud)


def link_url(text: str) -> str:
    """argparse type: a pymavlink URL checked by :func:`parse_link_url` (returned as is)."""
    try:
        parse_link_url(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{shown(text)}: {exc}") from None
    return text


def host_port(text: str) -> str:
    """argparse type: ``HOST:PORT`` (port 0 = any free port) or ``none`` / empty."""
    if text in ("", "none"):
        return text
    try:
        split_host_port(text, lo_port=0)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{shown(text)}: {exc}; or 'none'") from None
    return text


# ---------------------------------------------------------------------------- output paths
def _existing_ancestor(p: Path) -> Path:
    for q in (p, *p.parents):
        if os.path.lexists(q):
            return q
    return Path(".")


def _make_dir(d: Path, what: str, value: Any) -> None:
    """Create ``d`` (and its parents) as a writable directory, else UsageError."""
    same = str(d) == os.fspath(value)
    it, sub = ("it", "") if same else (str(d), f"{d} ")
    anc = _existing_ancestor(d)
    if anc != d and not anc.is_dir():
        raise UsageError(what, value, f"{anc} is not a directory, so {it} cannot be made; "
                                      f"allowed a directory that can be created")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise UsageError(what, value, f"{sub}exists and is not a directory") from None
    except OSError as exc:
        raise UsageError(what, value,
                         f"{sub}cannot be created ({exc.strerror or exc})") from None
    if not d.is_dir():
        raise UsageError(what, value, f"{sub}exists and is not a directory")
    if not os.access(d, os.W_OK | os.X_OK):
        raise UsageError(what, value, f"{sub}is not writable; allowed a writable directory")


def check_out_dir(path: str | os.PathLike[str], what: str = "--out") -> Path:
    """An output directory, created if needed, that can be written; else UsageError."""
    if not os.fspath(path):
        raise UsageError(what, path, "an empty path: name a directory")
    p = Path(path)
    _make_dir(p, what, path)
    return p


def check_out_file(path: str | os.PathLike[str], what: str) -> Path:
    """An output file whose directory exists or can be made and that can be written (a
    regular file or a device such as /dev/null, never a FIFO); else UsageError."""
    name = os.fspath(path)
    if not name or name.endswith(("/", os.sep)):
        raise UsageError(what, path, "allowed a file name")
    p = Path(name)
    if os.path.lexists(p) and not p.exists():
        raise UsageError(what, path, "is a dangling symbolic link")
    if p.exists():
        mode = p.stat().st_mode
        if stat.S_ISDIR(mode):
            raise UsageError(what, path, "is a directory; allowed a file name")
        if stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode):
            raise UsageError(what, path, "is a FIFO or socket (writing would wait for a "
                                         "reader); allowed a regular file")
        if not os.access(p, os.W_OK):
            raise UsageError(what, path, "is not writable")
        return p
    _make_dir(p.parent, what, path)
    return p


# ---------------------------------------------------------------------------- keys
def _read_key(path: str) -> bytes:
    """A MAVLink 2 signing key file (:func:`offboard.link.keyfile.read_signing_key`)."""
    return read_signing_key(path)


def signing_key_path(flag: str | None, mission: Any) -> tuple[str, str] | None:
    """``(path, where it comes from)`` of the key file to use: ``--signing-key-file``,
    else the mission's ``link.signing_key_file`` (relative to the mission's directory)."""
    if flag is not None:
        return flag, "--signing-key-file"
    f = mission.link.signing_key_file
    if f is None:
        return None
    if not f:
        raise ConfigError(mission.file, "link.signing_key_file", f,
                          "an empty path: name a key file, or null for no signing")
    p = Path(f).expanduser()
    if not p.is_absolute():
        p = Path(mission.file).parent / p
    return str(p), f"the mission's link.signing_key_file in {mission.file}"


def load_signing_key(flag: str | None, mission: Any) -> bytes | None:
    """The key of :func:`signing_key_path`, read; says on stderr which file is used."""
    src = signing_key_path(flag, mission)
    if src is None:
        return None
    path, where = src
    try:
        key = read_signing_key(path)
    except ConfigError as exc:
        if flag is not None:
            raise
        raise ConfigError(mission.file, "link.signing_key_file", path, exc.allowed) from None
    print(f"offboard: signing with the key in {path} (from {where})", file=sys.stderr,
          flush=True)
    return key


# ---------------------------------------------------------------------------- commands
def cmd_check(a: argparse.Namespace, plant_thrust_max_n: float | None = None) -> int:
    """The pre-flight check that ``run`` does before arming; with ``--connect``, first the
    autopilot's parameters (read only: :mod:`offboard.runtime.paramcheck`)."""
    from offboard.config import load_mission
    from offboard.preflight import check

    mission = load_mission(a.mission)
    url = getattr(a, "connect", None)
    facts = None
    if url is not None:
        from offboard.link.connection import LinkError
        from offboard.mission.params import calibrated
        from offboard.runtime.paramcheck import read_autopilot

        key = load_signing_key(getattr(a, "signing_key_file", None), mission)
        print(f"offboard check: reading the autopilot's parameters on {url} (no command "
              f"but AUTOPILOT_VERSION and PARAM_REQUEST_READ)", flush=True)
        try:
            got = read_autopilot(mission, url, signing_key=key)
        except LinkError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_FAIL
        if got.facts is None:
            print(f"error: {got.why}", file=sys.stderr)
            return EXIT_FAIL
        facts = got.facts
        mission = calibrated(mission, facts) or mission
    report = check(mission, plant_thrust_max_n)
    print(report.format())
    if facts is None:
        return EXIT_OK if report.ok else EXIT_CONFIG
    print(facts.format())
    ok = report.ok and facts.ok
    why = [w for w, bad in (("pre-flight", not report.ok), ("autopilot", not facts.ok)) if bad]
    print("check: " + ("OK" if ok else f"REFUSED ({' and '.join(why)})"))
    return EXIT_OK if ok else EXIT_CONFIG


def cmd_run(a: argparse.Namespace) -> int:
    """Fly a mission over MAVLink against any vehicle."""
    from offboard.config import load_mission

    mission = load_mission(a.mission)
    if a.connect is None:  # --connect was checked by argparse
        try:
            parse_link_url(mission.link.url)
        except ValueError as exc:
            raise ConfigError(mission.file, "link.url", mission.link.url, str(exc)) from None
    check_out_dir(a.out, "--out")
    key = load_signing_key(a.signing_key_file, mission)
    from offboard.runtime.runner import Runner, RunOptions

    opts = RunOptions(url=a.connect, out_dir=a.out, lockstep=a.lockstep,
                      status_line=not a.quiet, signing_key=key,
                      busy_poll_s=None if a.busy_poll_ms is None else a.busy_poll_ms / 1000.0)
    return Runner(mission, opts).run()


def cmd_init(a: argparse.Namespace) -> int:
    """Copy the bundled example missions and plants into DIR for editing."""
    dest = check_out_dir(a.dir, "DIR")
    src = configs_dir()
    copied = []
    for sub in ("missions", "plants"):
        check_out_dir(dest / sub, "DIR")
        for f in sorted((src / sub).glob("*.yaml")):
            target = dest / sub / f.name
            if os.path.lexists(target) and not a.force:
                print(f"skipped {target} (exists; --force overwrites)")
                continue
            try:
                shutil.copyfile(f, target)
            except OSError as exc:
                raise UsageError("DIR", a.dir, f"{target} cannot be written "
                                               f"({exc.strerror or exc})") from None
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
    c.add_argument("--connect", default=None, type=link_url, metavar="URL",
                   help="also read the autopilot's parameters there (read only: no mode, "
                        "no arming) and check its failsafe, hover thrust and rate loop")
    c.add_argument("--signing-key-file", default=None, metavar="FILE",
                   help="with --connect: MAVLink 2 signing key (default: the mission's)")
    c.set_defaults(func=cmd_check)

    u = sub.add_parser("run", help="fly a mission over MAVLink (SITL, autopilot SITL, hardware)")
    u.add_argument("mission", help="mission YAML")
    u.add_argument("--connect", default=None, type=link_url, metavar="URL",
                   help="pymavlink URL (default: the mission's link.url, "
                        "udpin:127.0.0.1:14540); serial: /dev/ttyACM0,921600")
    u.add_argument("--out", default="out/run", help="output directory (default out/run)")
    u.add_argument("--lockstep", action="store_true",
                   help="answer every state (for a SITL running --lockstep)")
    u.add_argument("--busy-poll-ms", type=_nonneg_ms, default=None, metavar="MS",
                   help="lockstep: spin this long for the next state before blocking "
                        "(default 2 on two or more CPUs, else 0)")
    u.add_argument("--signing-key-file", default=None, metavar="FILE",
                   help="MAVLink 2 signing key (default: the mission's link.signing_key_file)")
    u.add_argument("--quiet", action="store_true", help="no status line")
    u.set_defaults(func=cmd_run)

    i = sub.add_parser("init", help="copy the bundled example missions and plants into DIR")
    i.add_argument("dir", help="directory to create (missions/ and plants/ inside)")
    i.add_argument("--force", action="store_true", help="overwrite files that exist")
    i.set_defaults(func=cmd_init)
    return {"check": c, "run": u, "init": i}


def exit_code_of(exc: SystemExit) -> int:
    """The exit code a ``SystemExit`` (argparse's) carries: None is 0, text is 2."""
    if exc.code is None:
        return EXIT_OK
    return exc.code if isinstance(exc.code, int) else EXIT_CONFIG


def run_parsed(args: argparse.Namespace) -> int:
    """Run a parsed command: a config or usage error (or an OS error that escaped) is one
    line and exit 2, Ctrl-C exit 130."""
    try:
        return int(args.func(args))
    except (ConfigError, UsageError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {_one_line(where + (exc.strerror or str(exc)))}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        return 130


def main(argv: list[str] | None = None) -> int:
    """Entry point of the vehicle-only CLI (``python -m offboard``)."""
    p = Parser(prog="offboard", description=__doc__)
    add_vehicle_commands(p.add_subparsers(dest="command", required=True))
    try:
        args = p.parse_args(sys.argv[1:] if argv is None else list(argv))
    except SystemExit as exc:  # argparse: a usage error exits 2 (one line), --help 0
        return exit_code_of(exc)
    return run_parsed(args)


if __name__ == "__main__":
    sys.exit(main())
