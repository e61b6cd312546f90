"""Config schema machinery: a :class:`Spec` per key (type, range, default, unit), the
coercion of one value and the validation of a document, and :class:`ConfigError`, whose
message is always one bounded line naming the file, the key, the value and what is
allowed (the CLI prints it and exits 2)."""

from __future__ import annotations

import datetime
import difflib
import math
import re
from dataclasses import dataclass
from typing import Any


class ConfigError(Exception):
    """A config value that is not allowed. ``str()`` is the user-facing message."""

    def __init__(self, file: str, key: str, value: Any, allowed: str) -> None:
        self.file, self.key, self.value, self.allowed = file, key, value, allowed
        msg = f"{file}: {clip_text(str(key), _KEY_CHARS)} = {_quote(value)}: "
        super().__init__(_one_line(msg + clip_text(str(allowed), _ALLOWED_CHARS)))


# A message is one bounded line whatever the file holds: the value is quoted up to
# _QUOTE_CHARS characters, the key and the explanation are clipped, and every character
# that is not printable (newlines, other line separators, control characters) is escaped.
_QUOTE_CHARS = 80
_KEY_CHARS = 200
_ALLOWED_CHARS = 1000


def clip_text(text: str, n: int) -> str:
    return text if len(text) <= n else f"{text[:n]}... ({len(text)} chars)"


def _one_line(text: str) -> str:
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


def _int_digits(x: int) -> str:
    if x.bit_length() <= 13_000:  # well inside Python's int-to-str digit limit
        return f"{len(str(abs(x)))} digits"
    return f"about {int(x.bit_length() * math.log10(2)) + 1} digits"


def _short_repr(x: Any, budget: list[int], depth: int) -> str:
    """``repr(x)``, stopping once about ``budget[0]`` characters are written.

    A collection cut short ends in ``...`` and sets ``budget[1]``.
    """
    room = max(budget[0], 0) + 1
    if isinstance(x, (str, bytes)):
        r = repr(x[:room])
    elif isinstance(x, int) and not isinstance(x, bool):
        r = repr(x) if x.bit_length() <= 13_000 else f"<an integer of {_int_digits(x)}>"
    elif isinstance(x, (list, tuple, set, frozenset, dict)):
        budget[0] -= 2
        parts: list[str] = []
        for i, item in enumerate(x.items() if isinstance(x, dict) else x):
            if i:
                budget[0] -= 2
            if budget[0] <= 0 or depth >= 6:
                parts.append("...")
                budget[1] = 1
                break
            if isinstance(x, dict):
                k = _short_repr(item[0], budget, depth + 1)
                budget[0] -= 2
                parts.append(f"{k}: {_short_repr(item[1], budget, depth + 1)}")
            else:
                parts.append(_short_repr(item, budget, depth + 1))
        body = ", ".join(parts)
        if isinstance(x, list):
            return f"[{body}]"
        if isinstance(x, tuple):
            return f"({body},)" if len(x) == 1 else f"({body})"
        if isinstance(x, dict) or x:
            return f"{{{body}}}"
        return f"{type(x).__name__}()"
    else:
        r = repr(x)[:room]
    budget[0] -= len(r)
    return r


def _quote(value: Any) -> str:
    """The value as the message shows it: its repr, cut to _QUOTE_CHARS characters."""
    if value is _MISSING:
        return "<missing>"
    budget = [_QUOTE_CHARS + 1, 0]
    try:
        text = _short_repr(value, budget, 0)
    except Exception:  # a value whose repr fails: say what it is
        return f"<{type(value).__name__}>"
    if len(text) <= _QUOTE_CHARS and not budget[1]:
        return text
    if isinstance(value, str):
        size = f"{len(value)} chars"
    elif isinstance(value, bytes):
        size = f"{len(value)} bytes"
    elif isinstance(value, (list, tuple, set, frozenset, dict)):
        size = f"{len(value)} items"
    elif isinstance(value, int) and not isinstance(value, bool):
        size = _int_digits(value)
    else:
        size = f"{len(text)} chars"
    if len(text) <= _QUOTE_CHARS:
        return f"{text} ({size})"
    return f"{text[:_QUOTE_CHARS]}... ({size})"


class _Missing:
    def __repr__(self) -> str:
        return "<missing>"


_MISSING: Any = _Missing()
REQUIRED: Any = _MISSING


@dataclass(frozen=True)
class Spec:
    """One key: ``kind`` in float|int|bool|str|vec3|vec2|floats|points|any, plus limits."""

    kind: str
    default: Any = REQUIRED
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[Any, ...] | None = None
    nullable: bool = False
    unit: str = ""
    doc: str = ""

    def describe(self) -> str:
        """Human text of what is allowed."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        what = {
            "float": "a number",
            "int": "an integer",
            "bool": "true or false",
            "str": "a string",
            "vec3": "a list of 3 numbers",
            "vec2": "a list of 2 numbers",
            "floats": "a list of numbers",
            "points": "a list of [x, y, z] points",
        }.get(self.kind, self.kind)
        rng = ""
        if self.lo is not None or self.hi is not None:
            lo = "-inf" if self.lo is None else f"{self.lo:g}"
            hi = "inf" if self.hi is None else f"{self.hi:g}"
            rng = f" in {'(' if self.lo_open or self.lo is None else '['}{lo}, {hi}"
            rng += ")" if self.hi_open or self.hi is None else "]"
        each = " (each)" if self.kind in ("vec3", "vec2", "floats") and rng else ""
        unit = f" {self.unit}" if self.unit else ""
        null = " or null" if self.nullable else ""
        return f"{what}{each}{rng}{unit}{null}"


Schema = dict[str, "Spec | Schema"]


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _check_range(spec: Spec, x: float) -> bool:
    if not math.isfinite(x):
        return False
    if spec.lo is not None and (x < spec.lo or (spec.lo_open and x == spec.lo)):
        return False
    return not (spec.hi is not None and (x > spec.hi or (spec.hi_open and x == spec.hi)))


_BOOL_WORDS = {True: ("yes", "on", "true"), False: ("no", "off", "false")}


def _as_float(x: Any) -> float | None:
    """``x`` as a float; None if it is not a number or too large for a float (10**400)."""
    if not _is_num(x):
        return None
    try:
        return float(x)
    except OverflowError:
        return None


def _in_range(spec: Spec, x: Any) -> bool:
    f = _as_float(x)
    return f is not None and _check_range(spec, f)


def _close(word: Any, options: list[str]) -> list[str]:
    """difflib's closest option to ``word``, not tried on a long word (it costs time)."""
    text = word if isinstance(word, str) else _quote(word)
    return difflib.get_close_matches(text, options, 1) if len(text) <= 100 else []


def _what(x: Any) -> str:
    """What YAML read, in words."""
    if isinstance(x, bool):
        return "a boolean"
    if x is None:
        return "null (an empty value)"
    if isinstance(x, LongNumber):
        return f"{'an' if x.kind == 'integer' else 'a'} {x.kind} literal too long to convert"
    for kinds, words in ((str, "text"), (int, "an integer"), (float, "a number"),
                         (datetime.date, "a date"), ((list, tuple), "a list"),
                         (dict, "a mapping"), (bytes, "binary data"),
                         ((set, frozenset), "a set")):
        if isinstance(x, kinds):
            return words
    return f"a {type(x).__name__}"


def _why_number(x: Any) -> str:
    """Why ``x`` is not a finite number, when it is not a matter of range."""
    if isinstance(x, bool):
        return " (YAML reads an unquoted yes/no/on/off/true/false as a boolean)"
    if isinstance(x, str):
        if re.fullmatch(r"\s*[-+]?[0-9]+,[0-9]+\s*", x):
            return " (YAML read text, not a number: write a decimal point, not a comma)"
        try:
            quoted = len(x) <= 100 and math.isfinite(float(x))
        except ValueError:
            quoted = False
        return " (YAML read text, not a number: is it quoted?)" if quoted else \
            " (YAML read text, not a number)"
    if _is_num(x):
        f = _as_float(x)
        if f is None:
            return " (too large for a number)"
        return " (not finite)" if not math.isfinite(f) else ""
    return f" (YAML read {_what(x)})"


def _why(spec: Spec, value: Any) -> str:
    """A hint on what YAML read, when that is why ``value`` does not fit ``spec``."""
    k = spec.kind
    if k in ("float", "int"):
        return _why_number(value)
    if k in ("vec3", "vec2", "floats", "points") and not isinstance(value, (list, tuple)):
        return f" (YAML read {_what(value)})"
    if k == "str" and not isinstance(value, str):
        if isinstance(value, bool):
            words = "/".join(_BOOL_WORDS[value])
            return f" (YAML reads an unquoted {words} as {str(value).lower()}: quote it)"
        if value is None:
            return f" (YAML read {_what(value)})"
        return f" (YAML read {_what(value)}: quote it to mean text)"
    if k == "bool" and not isinstance(value, bool):
        return f" (YAML read {_what(value)}: write true or false, unquoted)"
    return ""


def _coerce(spec: Spec, value: Any, file: str, key: str) -> Any:
    def bad() -> ConfigError:
        return ConfigError(file, key, value, f"must be {spec.describe()}{_why(spec, value)}")

    if value is None:
        if spec.nullable:
            return None
        raise bad()
    k = spec.kind
    if k == "any":
        return value
    if spec.choices is not None:
        if isinstance(value, bool) and not any(isinstance(c, bool) for c in spec.choices):
            # YAML 1.1 reads an unquoted off/on/yes/no as a boolean: take the word the
            # user meant when the choices hold exactly one of them
            meant = [c for c in spec.choices
                     if isinstance(c, str) and c.lower() in _BOOL_WORDS[value]]
            if len(meant) == 1:
                return meant[0]
            raise bad()
        if value not in spec.choices:
            close = _close(value, [str(c) for c in spec.choices])
            hint = f" (did you mean {close[0]!r}?)" if close else _why(spec, value)
            raise ConfigError(file, key, value, f"must be {spec.describe()}{hint}")
        return value
    if k == "float":
        if not _in_range(spec, value):
            raise bad()
        return float(value)
    if k == "int":
        if not isinstance(value, int) or isinstance(value, bool):
            raise bad()
        if not _in_range(spec, value):
            raise bad()
        return value
    if k == "bool":
        if not isinstance(value, bool):
            raise bad()
        return value
    if k == "str":
        if not isinstance(value, str) or not value:
            raise bad()
        return value
    if k in ("vec3", "vec2", "floats"):
        n = {"vec3": 3, "vec2": 2}.get(k)
        if not isinstance(value, (list, tuple)) or (n is not None and len(value) != n):
            raise bad()
        if k == "floats" and len(value) == 0:
            raise bad()
        for i, x in enumerate(value):
            if not _in_range(spec, x):
                raise ConfigError(file, f"{key}[{i}]", x,
                                  f"must be {spec.describe()}{_why_number(x)}")
        return tuple(float(x) for x in value)
    if k == "points":
        if not isinstance(value, (list, tuple)) or len(value) == 0:
            raise bad()
        out = []
        for i, pt in enumerate(value):
            if not isinstance(pt, (list, tuple)) or len(pt) != 3:
                raise ConfigError(file, f"{key}[{i}]", pt, "must be a point [x, y, z] in m")
            for j, x in enumerate(pt):
                f = _as_float(x)
                if f is None or not math.isfinite(f):
                    raise ConfigError(file, f"{key}[{i}][{j}]", x,
                                      f"must be a finite number (m){_why_number(x)}")
            out.append(tuple(float(x) for x in pt))
        return tuple(out)
    raise AssertionError(f"unknown spec kind {k}")


def validate(doc: Any, schema: Schema, file: str, prefix: str = "") -> dict[str, Any]:
    """Check ``doc`` against ``schema``: no unknown keys, every value in range, defaults filled."""
    where = prefix.rstrip(".") or "<top level>"
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise ConfigError(file, where, doc, "must be a mapping of keys to values")
    for key in doc:
        if key not in schema:
            close = _close(str(key), list(schema))
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                file, prefix + str(key), doc[key],
                f"unknown key (allowed here: {', '.join(sorted(schema))}){hint}",
            )
    out: dict[str, Any] = {}
    for key, spec in schema.items():
        full = prefix + key
        if isinstance(spec, dict):
            out[key] = validate(doc.get(key), spec, file, full + ".")
            continue
        if key not in doc:
            if spec.default is REQUIRED:
                raise ConfigError(file, full, _MISSING, f"is required: {spec.describe()}")
            out[key] = spec.default
            continue
        out[key] = _coerce(spec, doc[key], file, full)
    return out


class LongNumber:
    """A number literal too long to convert: refused by every numeric key."""

    def __init__(self, text: str, kind: str) -> None:
        self.text, self.kind = text, kind

    def __repr__(self) -> str:
        return f"<{self.kind} literal of {len(self.text)} characters>"
