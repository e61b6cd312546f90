"""A MAVLink 2 signing key file: 32 raw bytes, or 64 hex characters (an optional newline).

:func:`read_signing_key` looks before it reads: the path is ``stat``-ed first, and
anything that is not a regular file (a directory, a FIFO, a device, a socket) or is larger
than :data:`MAX_KEY_FILE_BYTES` is refused without being opened for reading, so a FIFO
cannot hang the app and ``/dev/zero`` cannot fill its memory. The file is then opened
non-blocking and checked again on the open descriptor (should it have been swapped in
between). A key file that group or others may access is used, with a one-line warning.
Every refusal is a :class:`~offboard.config.ConfigError` (one line, exit 2 at the CLI).
"""

from __future__ import annotations

import os
import stat
import sys
from collections.abc import Callable

from offboard.config import ConfigError

KEY_BYTES = 32
MAX_KEY_FILE_BYTES = 1024
_HEX = frozenset(b"0123456789abcdefABCDEF")
_ALLOWED = "must be 32 raw bytes or 64 hex characters (an optional trailing newline)"


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a regular file"


def _check(name: str, st: os.stat_result) -> None:
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(name, "<signing key>", name,
                          f"is {_kind(st.st_mode)}, not a regular file: not read")
    if st.st_size > MAX_KEY_FILE_BYTES:
        raise ConfigError(name, "<signing key>", f"{st.st_size} bytes",
                          f"is larger than {MAX_KEY_FILE_BYTES} bytes: not read; {_ALLOWED}")


def _warn_stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def read_signing_key(path: str | os.PathLike[str], *,
                     warn: Callable[[str], None] | None = None) -> bytes:
    """The 32-byte key in ``path``; :class:`ConfigError` (one line) if it is not one.

    ``warn`` receives the one-line ``warning: ...`` for a file that group or others may
    read or write (default: printed on stderr); the key is used all the same.
    """
    name = os.fspath(path)
    if not name:
        raise ConfigError("<signing key>", "<file>", name, "an empty path: name a key file")
    try:
        st = os.stat(name)
        _check(name, st)
        flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
        fd = os.open(name, flags | getattr(os, "O_BINARY", 0))
        with os.fdopen(fd, "rb") as f:
            st = os.fstat(f.fileno())
            _check(name, st)
            data = f.read(MAX_KEY_FILE_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(name, "<signing key>", name, "file not found") from None
    except OSError as exc:
        raise ConfigError(name, "<signing key>", name,
                          f"cannot be read ({exc.strerror or exc})") from None
    if len(data) > MAX_KEY_FILE_BYTES:
        raise ConfigError(name, "<signing key>", f"more than {MAX_KEY_FILE_BYTES} bytes",
                          f"is too large; {_ALLOWED}")
    key = _parse(data)
    if key is None:
        raise ConfigError(name, "<signing key>", f"{len(data)} bytes", _ALLOWED)
    if st.st_mode & 0o077:
        (warn or _warn_stderr)(
            f"warning: signing key file {name} is accessible by group or others (mode "
            f"{stat.S_IMODE(st.st_mode):04o}); chmod 600 it")
    return key


def _parse(data: bytes) -> bytes | None:
    """32 raw bytes, or 64 hex characters with surrounding whitespace; else None."""
    text = data.strip()
    if len(text) == 2 * KEY_BYTES and all(c in _HEX for c in text):
        return bytes.fromhex(text.decode("ascii"))
    if len(data) == KEY_BYTES:
        return data
    return None


__all__ = ["KEY_BYTES", "MAX_KEY_FILE_BYTES", "read_signing_key"]
