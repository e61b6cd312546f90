"""Reading a YAML file that may be hostile or careless: bounded size, UTF-8 only, no
duplicate keys, bounded aliases, nesting and node count, YAML 1.2 floats; every failure a
one-line :class:`~offboard.config.schema.ConfigError`. Then :func:`load` validates the
document against a schema and builds the typed config."""

from __future__ import annotations

import os
import re
import stat
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn, cast

import yaml
from yaml.composer import Composer
from yaml.constructor import ConstructorError, SafeConstructor
from yaml.events import AliasEvent, Event
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode
from yaml.reader import Reader
from yaml.resolver import Resolver

from offboard.config.schema import ConfigError, LongNumber, Schema, clip_text, validate

_MAX_BYTES = 1 << 20  # 1 MiB: a mission is a few kB
_MAX_DEPTH = 50  # levels of nesting, top mapping and leaf included (a mission needs 5)
_MAX_ALIASES = 100  # *alias references in one file
_MAX_NODES = 10_000  # values, keys and collections, aliases expanded
_NUMBER_CHARS = 1000  # a longer number literal is not converted (int() is quadratic)

_MERGE_TAG = "tag:yaml.org,2002:merge"
_VALUE_TAG = "tag:yaml.org,2002:value"


class _Duplicate:
    def __repr__(self) -> str:
        return "<duplicate>"


_DUPLICATE: Any = _Duplicate()


def _where(mark: Any) -> str:
    return f"line {mark.line + 1}, column {mark.column + 1}" if mark else "unknown position"


if getattr(yaml, "__with_libyaml__", False):
    # scanner and parser in C (libyaml); the stub re-exports CParser only implicitly
    from yaml.cyaml import CParser as _Parser  # type: ignore[attr-defined]
else:  # pragma: no cover - PyYAML without libyaml
    from yaml.parser import Parser
    from yaml.scanner import Scanner

    class _Parser(Reader, Scanner, Parser):  # type: ignore[no-redef]
        def __init__(self, stream: str) -> None:
            Reader.__init__(self, stream)
            Scanner.__init__(self)
            Parser.__init__(self)


class _Loader(_Parser, Composer, SafeConstructor, Resolver):
    """A SafeLoader that refuses, while it composes, what would blow up later.

    Parsing is libyaml's (when present), composing is PyYAML's with limits: nesting
    depth, alias references, and the node count with every alias expanded (a "billion
    laughs" file is refused at the alias that crosses the bound, before anything is
    built); a recursive alias is refused. Before construction every mapping is checked
    for a key given twice. Numbers follow YAML 1.2 as well (``5e0``, ``1e-3``), and a
    number literal too long to convert is kept as an unconvertible placeholder.
    """

    def __init__(self, text: str, file: str) -> None:
        _Parser.__init__(self, text)
        Composer.__init__(self)
        SafeConstructor.__init__(self)
        Resolver.__init__(self)
        self.file = file
        self._depth = 0
        self._aliases = 0
        self._nodes = 0
        # id(node) -> (node count, height) of the node with its aliases expanded
        self._shape: dict[int, tuple[int, int]] = {}

    # Composer's versions, not the C parser's own composer
    check_node = Composer.check_node
    get_node = Composer.get_node

    def _refuse(self, mark: Any, allowed: str) -> NoReturn:
        raise ConfigError(self.file, "<yaml>", _where(mark), allowed)

    def _count(self, n: int, mark: Any, alias: bool) -> None:
        self._nodes += n
        if self._nodes > _MAX_NODES:
            if alias:
                self._refuse(mark, f"aliases expand the file beyond {_MAX_NODES} nodes "
                                   "(values, keys and collections): nested aliases, as in a "
                                   "'billion laughs' file, are refused")
            self._refuse(mark, f"holds more than {_MAX_NODES} nodes (values, keys and "
                               "collections): too large for a config")

    def get_single_node(self) -> Node | None:
        node = Composer.get_single_node(self)
        if node is not None:
            self._check_duplicate_keys(node)
        return node

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        event = cast(Event, self.peek_event())  # composing: an event is there
        mark = event.start_mark
        if self._depth >= _MAX_DEPTH:
            self._refuse(mark, f"nests lists and mappings deeper than {_MAX_DEPTH} levels")
        if isinstance(event, AliasEvent):
            target = self.anchors.get(event.anchor)
            if target is not None:  # else Composer raises "found undefined alias"
                shape = self._shape.get(id(target))
                if shape is None:
                    self._refuse(mark, f"alias *{event.anchor} is inside the node it refers "
                                       "to: a recursive structure is not a config")
                self._aliases += 1
                if self._aliases > _MAX_ALIASES:
                    self._refuse(mark, f"uses more than {_MAX_ALIASES} aliases (*name)")
                self._count(shape[0], mark, alias=True)
                if self._depth + shape[1] > _MAX_DEPTH:
                    self._refuse(mark, f"nests lists and mappings deeper than {_MAX_DEPTH} "
                                       f"levels once alias *{event.anchor} is expanded")
            return Composer.compose_node(self, parent, index)
        self._count(1, mark, alias=False)
        self._depth += 1
        try:
            node = Composer.compose_node(self, parent, index)
        finally:
            self._depth -= 1
        if isinstance(node, SequenceNode):
            children = node.value
        elif isinstance(node, MappingNode):
            children = [n for kv in node.value for n in kv]
        else:
            children = []
        shapes = [self._shape[id(c)] for c in children]
        self._shape[id(node)] = (1 + sum(n for n, _ in shapes),
                                 1 + max((h for _, h in shapes), default=0))
        return node

    def _check_duplicate_keys(self, root: Node) -> None:
        """Refuse a mapping that gives a key twice (YAML would keep the last silently)."""
        seen: set[int] = set()
        todo: list[tuple[Node, str]] = [(root, "")]
        while todo:
            node, path = todo.pop()
            if id(node) in seen:  # an anchored node met again through an alias
                continue
            seen.add(id(node))
            children: list[tuple[Node, str]] = []
            if isinstance(node, SequenceNode):
                children = [(c, f"{path}[{i}]") for i, c in enumerate(node.value)]
            elif isinstance(node, MappingNode):
                lines: dict[Any, int] = {}
                for k, v in node.value:
                    if not isinstance(k, ScalarNode) or k.tag == _MERGE_TAG:
                        children += [(k, path), (v, path)]
                        continue
                    if k.tag == _VALUE_TAG:  # the key "=": a string (as flatten_mapping does)
                        k.tag = "tag:yaml.org,2002:str"
                    key = self.construct_object(k)
                    name = f"{path}.{key}" if path else str(key)
                    line = k.start_mark.line + 1
                    if key in lines:
                        raise ConfigError(self.file, name, _DUPLICATE,
                                          f"key appears twice, lines {lines[key]} and {line}")
                    lines[key] = line
                    children.append((v, name))
            todo.extend(reversed(children))

    def construct_object(self, node: Node, deep: bool = False) -> Any:
        try:
            return SafeConstructor.construct_object(self, node, deep)
        except (ValueError, TypeError, KeyError, AttributeError, OverflowError) as exc:
            kind = node.tag.rsplit(":", 1)[-1]
            what = (f"{clip_text(node.value, 40)!r} as {kind}" if isinstance(node, ScalarNode)
                    else f"a {node.id} as {kind}")  # type: ignore[attr-defined]
            raise ConstructorError(None, None, f"cannot read {what} ({exc})",
                                   node.start_mark) from None

    def construct_yaml_int(self, node: ScalarNode) -> Any:
        if len(node.value) > _NUMBER_CHARS:
            return LongNumber(node.value, "integer")
        return SafeConstructor.construct_yaml_int(self, node)

    def construct_yaml_float(self, node: ScalarNode) -> Any:
        if len(node.value) > _NUMBER_CHARS:
            return LongNumber(node.value, "number")
        return SafeConstructor.construct_yaml_float(self, node)


# (the stubs bound the loader type to PyYAML's own loaders)
_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_yaml_int)  # type: ignore[type-var]
_Loader.add_constructor("tag:yaml.org,2002:float", _Loader.construct_yaml_float)  # type: ignore[type-var]
# YAML 1.2 floats that PyYAML's YAML 1.1 pattern reads as text: an exponent without a
# dot or without a sign (5e0, 1e-3, 1E3, 1.5e3). Plain integers still match int first.
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def _read_bytes(p: Path) -> bytes:
    """The file's bytes; a path that is not a regular file, or too big, is never read."""
    name = str(p)

    def check(st: os.stat_result) -> None:
        mode = st.st_mode
        if stat.S_ISDIR(mode):
            raise ConfigError(name, "<file>", name, "is a directory, not a config file")
        if not stat.S_ISREG(mode):
            what = ("a FIFO (named pipe)" if stat.S_ISFIFO(mode)
                    else "a socket" if stat.S_ISSOCK(mode)
                    else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
                    else "not a regular file")
            raise ConfigError(name, "<file>", name,
                              f"is {what}, not a regular file: not read")
        if st.st_size > _MAX_BYTES:
            raise ConfigError(name, "<file>", f"{st.st_size} bytes",
                              f"is larger than the {_MAX_BYTES} bytes (1 MiB) a config "
                              "may have")

    try:
        check(os.stat(p))
        # O_NONBLOCK: should a FIFO replace the file now, opening it does not wait
        flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
        fd = os.open(p, flags | getattr(os, "O_BINARY", 0))
        with os.fdopen(fd, "rb") as f:
            check(os.fstat(f.fileno()))
            data = f.read(_MAX_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(name, "<file>", name, "file not found") from None
    except OSError as exc:
        why = exc.strerror or str(exc)
        raise ConfigError(name, "<file>", name, f"cannot be read ({why})") from None
    if len(data) > _MAX_BYTES:
        raise ConfigError(name, "<file>", f"more than {_MAX_BYTES} bytes",
                          f"is larger than the {_MAX_BYTES} bytes (1 MiB) a config may have")
    return data


def _line_col(data: bytes | str, pos: int) -> str:
    nl: Any = b"\n" if isinstance(data, bytes) else "\n"
    line = data.count(nl, 0, pos) + 1
    col = pos - (data.rfind(nl, 0, pos) + 1) + 1
    return f"line {line}, column {col}"


def _decode(data: bytes, name: str) -> str:
    """UTF-8 text (a byte-order mark is dropped), else a ConfigError saying what it is."""
    for bom, enc in ((b"\x00\x00\xfe\xff", "UTF-32"), (b"\xff\xfe\x00\x00", "UTF-32"),
                     (b"\xfe\xff", "UTF-16"), (b"\xff\xfe", "UTF-16")):
        if data.startswith(bom):
            raise ConfigError(name, "<file>", f"{enc} byte-order mark",
                              f"is not UTF-8 text (it is {enc}): save it as UTF-8")
    nul = data.find(b"\x00")
    if nul >= 0:
        raise ConfigError(name, "<file>", f"byte {nul}, {_line_col(data, nul)}",
                          "contains NUL bytes: binary data (or UTF-16/32 text), not a YAML "
                          "config")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(name, "<file>",
                          f"byte 0x{data[exc.start]:02x}, {_line_col(data, exc.start)}",
                          "is not UTF-8 text (Latin-1, or binary?): save it as UTF-8") from None
    bad = Reader.NON_PRINTABLE.search(text)
    if bad:
        raise ConfigError(name, "<file>", _line_col(text, bad.start()),
                          f"contains the control character U+{ord(bad.group()):04X}, which "
                          "YAML does not allow")
    return text


def load_yaml(path: str | Path) -> Any:
    """Read a YAML config; anything wrong with it becomes a one-line ConfigError.

    The file must be a regular file of at most 1 MiB of UTF-8 text; the YAML must nest
    at most 50 deep, use at most 100 aliases, expand to at most 10000 nodes, give no
    key twice and hold one non-empty document.
    """
    p = Path(path)
    name = str(p)
    text = _decode(_read_bytes(p), name)
    loader = _Loader(text, name)
    try:
        node = loader.get_single_node()
        if node is None:
            raise ConfigError(name, "<top level>", None,
                              "the file holds no YAML document (it is empty or only "
                              "comments): a mapping of keys to values is expected")
        doc = loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        context = getattr(exc, "context", None)
        if context and problem.startswith("but "):  # "expected X" "but found Y"
            problem = f"{context} {problem}"
        raise ConfigError(name, "<yaml>", _where(mark),
                          f"is not valid YAML: {problem}") from None
    except (ValueError, TypeError, KeyError, AttributeError, OverflowError,
            RecursionError) as exc:  # a last net: never a traceback for a config file
        raise ConfigError(name, "<yaml>", "unknown position",
                          f"cannot be read: {type(exc).__name__}: {exc}") from None
    finally:
        loader.dispose()
    if doc is None:
        raise ConfigError(name, "<top level>", None, "the document is empty (null): a mapping "
                          "of keys to values is expected")
    return doc


def cross_check(file: str, key: str, value: Any, ok: bool, allowed: str) -> None:
    """Raise a ConfigError for a rule that spans several keys."""
    if not ok:
        raise ConfigError(file, key, value, allowed)


def load(path: str | Path, schema: Schema, post: Callable[[dict[str, Any], str], Any]) -> Any:
    """Load, validate and build: ``post(validated_dict, file)`` returns the typed config."""
    doc = load_yaml(path)
    data = validate(doc, schema, str(path))
    return post(data, str(path))
