"""Hostile and careless config files: every one is refused fast, in one line, exit code 2.

The loader (:func:`offboard.config.load_yaml`) must hold against files built to hurt
(nested aliases, deep nesting, huge numbers, devices and FIFOs, binary data) and files
written in a hurry (duplicated keys, another encoding, YAML 1.1's ``off`` and ``5e0``).

* ``test_hostile_file_through_cli``: a table of hostile files, each run through
  ``python -m offboard.cli check FILE`` in a child process with a 1 GiB address-space
  limit: exit code 2, exactly one line on stderr naming the file and the reason, no
  traceback, bounded length, and a wall-clock guard (a hang guard, not a benchmark).
* The unit tests call ``load_yaml`` / ``load_mission`` / ``ConfigError`` directly for
  each item, with the boundaries (100 aliases, 50 levels, 1 MiB) and the values that
  must still load (merge keys, ``5e0``, ``off`` for a choice that holds ``'off'``, a
  UTF-8 byte-order mark).
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
import threading
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import pytest

from offboard.config import ConfigError, load_mission, load_yaml

ROOT = Path(__file__).resolve().parent.parent
DEMO = next(p for p in (ROOT / "configs" / "missions" / "demo.yaml",
                        ROOT / "offboard" / "configs" / "missions" / "demo.yaml") if p.exists())
DEMO_TEXT = DEMO.read_text()
MIB = 1 << 20
CLI_SECONDS = 10.0  # generous: each refusal takes milliseconds; the host is noisy


def demo_with(old: str, new: str) -> str:
    """The demo mission with one piece of text replaced (it must be there)."""
    assert old in DEMO_TEXT, old
    return DEMO_TEXT.replace(old, new, 1)


def line_of(text: str, fragment: str, nth: int = 1) -> int:
    """1-based line of the ``nth`` line starting with ``fragment``."""
    hits = [i + 1 for i, ln in enumerate(text.splitlines()) if ln.startswith(fragment)]
    return hits[nth - 1]


def laughs(levels: int = 9) -> str:
    """The "billion laughs": each level is 9 aliases of the one before (9**9 leaves)."""
    rows = ['&l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    rows += [f"&l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]" for i in range(1, levels)]
    return "[" + ", ".join(rows) + "]"


def alias_chain(n: int = 5, depth: int = 40) -> str:
    """Anchors each ``depth`` lists deep around an alias of the previous one."""
    rows = []
    for i in range(n):
        inner = f"*a{i - 1}" if i else "1"
        rows.append(f"a{i}: &a{i} " + "[" * depth + inner + "]" * depth)
    return "\n".join(rows) + "\n"


def deep_map(levels: int) -> str:
    return "".join("  " * i + f"k{i}:\n" for i in range(levels)) + "  " * levels + "v: 1\n"


# --------------------------------------------------------------------------
# The table: each builder writes its file under tmp_path and returns
# (path, fragments the one-line message must contain)
# --------------------------------------------------------------------------

Case = Callable[[Path], tuple[Path, list[str]]]


def _text(name: str, text: str, *frags: str) -> Case:
    def build(tmp: Path) -> tuple[Path, list[str]]:
        f = tmp / f"{name}.yaml"
        f.write_text(text, encoding="utf-8")
        return f, list(frags)
    return build


def _bytes(name: str, data: bytes, *frags: str) -> Case:
    def build(tmp: Path) -> tuple[Path, list[str]]:
        f = tmp / f"{name}.yaml"
        f.write_bytes(data)
        return f, list(frags)
    return build


def _duplicate_top(tmp: Path) -> tuple[Path, list[str]]:
    text = DEMO_TEXT + "safety:\n  action: hold\n"
    f = tmp / "dup_top.yaml"
    f.write_text(text)
    a, b = line_of(text, "safety:"), line_of(text, "safety:", 2)
    return f, [f"{f}: safety = <duplicate>: key appears twice, lines {a} and {b}"]


def _duplicate_nested(tmp: Path) -> tuple[Path, list[str]]:
    text = demo_with("  k2: 3.0\n", "  k2: 3.0\n  k1: 7.0\n")
    f = tmp / "dup_nested.yaml"
    f.write_text(text)
    a, b = line_of(text, "  k1:"), line_of(text, "  k1:", 2)
    return f, [f"controller.k1 = <duplicate>: key appears twice, lines {a} and {b}"]


def _directory(tmp: Path) -> tuple[Path, list[str]]:
    d = tmp / "a_directory.yaml"
    d.mkdir()
    return d, ["is a directory"]


def _fifo(tmp: Path) -> tuple[Path, list[str]]:
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs here")
    f = tmp / "pipe.yaml"
    os.mkfifo(f)  # reading it would wait for a writer forever
    return f, ["FIFO", "not read"]


def _device(target: str) -> Case:
    def build(tmp: Path) -> tuple[Path, list[str]]:
        if not Path(target).exists():
            pytest.skip(f"no {target}")
        f = tmp / f"device_{Path(target).name}.yaml"
        f.symlink_to(target)  # /dev/zero never ends; /dev/null reads as an empty file
        return f, ["is a device", "not read"]
    return build


def _missing(tmp: Path) -> tuple[Path, list[str]]:
    return tmp / "no_such_mission.yaml", ["file not found"]


def _symlink_loop(tmp: Path) -> tuple[Path, list[str]]:
    f = tmp / "loop.yaml"
    f.symlink_to(tmp / "loop.yaml")
    return f, ["cannot be read"]


def _newline_in_name(tmp: Path) -> tuple[Path, list[str]]:
    f = tmp / "evil\nname.yaml"
    f.write_text(demo_with("k1: 5.0", "k1: -1"))
    # the message names the file with the newline escaped, on one line
    return f, [str(f).replace("\n", "\\n"), "controller.k1 = -1"]


def _unsafe_tag(tmp: Path) -> tuple[Path, list[str]]:
    marker = tmp / "pwned"
    f = tmp / "unsafe.yaml"
    f.write_text(DEMO_TEXT + f"x: !!python/object/apply:os.system ['touch {marker}']\n")
    return f, ["could not determine a constructor"]


HUGE = 900_000  # characters: under the 1 MiB cap
ESCAPED_KEY = "bad\\nkey"

CASES: dict[str, Case] = {
    # 1. aliases
    "billion_laughs": _text("laughs", demo_with(
        "description: cargo mass steps on the case i path, rate output at 250 Hz, "
        "from the ground", "description: " + laughs()),
        "aliases expand the file beyond 10000 nodes", "billion laughs"),
    "alias_flood": _text("aliases", DEMO_TEXT + "x: &x 1\ny: [" + ", ".join(["*x"] * 101) + "]\n",
                         "more than 100 aliases"),
    "recursive_alias": _text("recursive", demo_with(
        "trajectory:\n  type: lissajous", "trajectory: &t\n  me: *t\n  type: lissajous"),
        "alias *t is inside the node it refers to", "recursive"),
    "alias_deepens": _text("alias_depth", alias_chain(), "deeper than 50 levels once alias"),
    "undefined_alias": _text("undefined", DEMO_TEXT + "x: *nope\n", "undefined alias"),
    # 2. duplicate keys
    "duplicate_top_key": _duplicate_top,
    "duplicate_nested_key": _duplicate_nested,
    # 3. what the path is
    "oversize": _text("big", "# " + "x" * MIB + "\n" + DEMO_TEXT, "larger than the 1048576 bytes"),
    "directory": _directory,
    "fifo": _fifo,
    "dev_zero": _device("/dev/zero"),
    "dev_null": _device("/dev/null"),
    "missing": _missing,
    "symlink_loop": _symlink_loop,
    "newline_in_file_name": _newline_in_name,
    # 4. bounded quotes, one line
    "huge_string_value": _text("huge_str", demo_with("k1: 5.0", f"k1: '{'x' * HUGE}'"),
                               "controller.k1 = 'xxxx", f"... ({HUGE} chars)", "(0, 1000]"),
    "huge_block_scalar": _text("block", demo_with(
        "output: rate", "output: |\n" + "    line of text\n" * 2000),
        "controller.output = 'line of text\\nline", "(26000 chars)", "one of"),
    "huge_key": _text("huge_key", DEMO_TEXT + "? " + "k" * HUGE + "\n: 1\n",
                      f"... ({HUGE} chars) = 1: unknown key"),
    "newline_in_key": _text("nl_key", DEMO_TEXT + '"bad\\nkey": 1\n', f"{ESCAPED_KEY} = 1"),
    # 5. encodings and binary
    "latin1": _bytes("latin1", demo_with("description: cargo", "description: caf\xe9 cargo")
                     .encode("latin-1"), "is not UTF-8 text", "byte 0xe9, line 6"),
    "utf16_bom": _bytes("utf16", DEMO_TEXT.encode("utf-16"), "is not UTF-8 text", "UTF-16"),
    "utf16_no_bom": _bytes("utf16le", DEMO_TEXT.encode("utf-16-le"), "contains NUL bytes"),
    "utf32": _bytes("utf32", DEMO_TEXT.encode("utf-32"), "is not UTF-8 text", "UTF-32"),
    "binary": _bytes("binary", b"\x00" + random.Random(7).randbytes(4095), "contains NUL bytes"),
    "binary_no_nul": _bytes("binary_high", bytes(range(128, 256)) * 16, "is not UTF-8 text"),
    "control_char": _text("ctrl", demo_with("name: demo", "name: de\x1bmo"),
                          "control character U+001B", "line 5"),
    # 6. nesting
    "deep_flow_100000": _text("deep_flow", "trajectory: " + "[" * 100_000 + "]" * 100_000 + "\n",
                              "nest"),
    "deep_flow_60": _text("deep_flow_60", "trajectory: " + "[" * 60 + "]" * 60 + "\n",
                          "nests lists and mappings deeper than 50 levels"),
    "deep_mapping_60": _text("deep_map", deep_map(60),
                             "nests lists and mappings deeper than 50 levels"),
    "too_many_nodes": _text("nodes", DEMO_TEXT + "x: [" + ", ".join(["1"] * 20_000) + "]\n",
                            "more than 10000 nodes"),
    # 7. numbers
    "int_10e400": _text("bigint", demo_with("k1: 5.0", "k1: 1" + "0" * 400),
                        "controller.k1 = 1000", "... (401 digits)", "(0, 1000]",
                        "too large for a number"),
    "int_5000_digits": _text("bigger", demo_with("k1: 5.0", "k1: 1" + "0" * 5000),
                             "controller.k1 = <integer literal of 5001 characters>",
                             "(0, 1000]"),
    "int_key_10e400": _text("bigsysid", demo_with("target_sysid: 1", "target_sysid: 1" + "0" * 400),
                            "link.target_sysid = 1000", "an integer in [1, 255]"),
    "float_1e400": _text("bigfloat", demo_with("k1: 5.0", "k1: 1e400"),
                         "controller.k1 = inf", "not finite"),
    "vec3_inf": _text("vecinf", demo_with("b_hat_m_s2: [0.0, 0.0, 0.0]",
                                          "b_hat_m_s2: [0.0, .inf, 0.0]"),
                      "controller.initial.b_hat_m_s2[1] = inf", "not finite"),
    "sexagesimal_120k": _text("sexa", demo_with("duration_s: 60", "duration_s: 1" + ":59" * 40_000),
                              "duration_s = <integer literal of", "(0, 86400] s"),
    "bad_date": _text("bad_date", demo_with("name: demo", "name: 2024-13-45"),
                      "cannot read '2024-13-45' as timestamp", "line 5"),
    "float_tag_text": _text("float_tag", demo_with("k1: 5.0", "k1: !!float abc"),
                            "cannot read 'abc' as float"),
    "bool_tag_text": _text("bool_tag", demo_with("k1: 5.0", "k1: !!bool maybe"),
                           "cannot read 'maybe' as bool"),
    "unsafe_tag": _unsafe_tag,
    # 8. YAML 1.1 quirks
    "yaw_off": _text("yaw_off", demo_with("mode: hold", "mode: off"),
                     "controller.yaw.mode = False", "YAML reads an unquoted no/off/false as "
                     "false: quote it"),
    "output_on": _text("output_on", demo_with("output: rate", "output: on"),
                       "controller.output = True", "yes/on/true as true: quote it"),
    "text_for_number": _text("five", demo_with("k1: 5.0", "k1: five"),
                             "controller.k1 = 'five'", "YAML read text, not a number"),
    "comma_decimal": _text("comma", demo_with("k1: 5.0", "k1: 5,5"),
                           "controller.k1 = '5,5'", "decimal point, not a comma"),
    # 9. not a mapping
    "top_level_list": _text("list", "- 1\n- 2\n", "<top level> = [1, 2]: must be a mapping"),
    "top_level_scalar": _text("scalar", "just some words\n",
                              "<top level> = 'just some words': must be a mapping"),
    "empty_file": _text("empty", "", "holds no YAML document"),
    "only_comments": _text("comments", "# a mission\n# to be written\n", "holds no YAML document"),
    "two_documents": _text("two_docs", DEMO_TEXT + "---\nname: again\n",
                           "expected a single document in the stream but found another"),
}


def _limit_memory() -> None:  # pragma: no cover - runs in the child
    try:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))
    except (ImportError, ValueError, OSError):
        pass


def run_check(path: Path) -> tuple[subprocess.CompletedProcess[str], float]:
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "offboard.cli", "check", str(path)],
                       capture_output=True, text=True, encoding="utf-8", errors="replace",
                       timeout=20, cwd=ROOT,
                       preexec_fn=_limit_memory if os.name == "posix" else None)
    return p, time.monotonic() - t0


def test_table_is_large_enough() -> None:
    assert len(CASES) >= 25


@pytest.mark.parametrize("name", list(CASES))
def test_hostile_file_through_cli(tmp_path: Path, name: str) -> None:
    path, frags = CASES[name](tmp_path)
    p, dt = run_check(path)
    err = p.stderr
    lines = err.strip().splitlines()
    assert p.returncode == 2, (p.returncode, err[-2000:], p.stdout[-2000:])
    assert "Traceback" not in err, err[-2000:]
    assert len(lines) == 1, err[:2000]
    line = lines[0]
    assert line.startswith("error: "), line[:500]
    named = str(path).replace("\n", "\\n")
    assert named in line, line[:500]
    for frag in frags:
        assert frag in line, (frag, line[:1000])
    assert len(line) < 1500, line[:1500]  # the message is bounded, whatever the file holds
    assert dt < CLI_SECONDS, f"{name}: {dt:.1f} s"
    assert not (tmp_path / "pwned").exists()


# --------------------------------------------------------------------------
# Unit tests: each item directly, with its boundaries
# --------------------------------------------------------------------------

def write(tmp: Path, text: str, name: str = "m.yaml") -> Path:
    f = tmp / name
    f.write_text(text, encoding="utf-8")
    return f


def refusal(fn: Callable[[Path], object], f: Path) -> str:
    with pytest.raises(ConfigError) as ei:
        fn(f)
    msg = str(ei.value)
    assert msg.startswith(f"{f}: ") and "\n" not in msg, msg
    return msg


# 1. aliases ---------------------------------------------------------------

def test_billion_laughs_refused_fast_and_small(tmp_path: Path) -> None:
    f = write(tmp_path, f"name: demo\ndescription: {laughs()}\n")
    assert f.stat().st_size < 700
    tracemalloc.start()
    t0 = time.monotonic()
    try:
        msg = refusal(load_yaml, f)
        dt = time.monotonic() - t0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "aliases expand the file beyond 10000 nodes" in msg and "billion laughs" in msg
    assert "<yaml> = 'line 2, column" in msg
    assert dt < 2.0, dt  # milliseconds in fact: refused at the alias that crosses the bound
    assert peak < 20 * MIB, peak


def test_alias_count_boundary(tmp_path: Path) -> None:
    ok = write(tmp_path, "x: &x 1\ny: [" + ", ".join(["*x"] * 100) + "]\n", "ok.yaml")
    assert load_yaml(ok)["y"] == [1] * 100
    bad = write(tmp_path, "x: &x 1\ny: [" + ", ".join(["*x"] * 101) + "]\n", "bad.yaml")
    assert "uses more than 100 aliases" in refusal(load_yaml, bad)


def test_alias_expansion_counts_nested_aliases(tmp_path: Path) -> None:
    """Few aliases can still expand to many nodes: the expanded count is what is bounded."""
    rows = ["a0: &a0 [" + ", ".join(["0"] * 99) + "]"]
    rows += [f"a{i}: &a{i} [*a{i - 1}, *a{i - 1}]" for i in range(1, 8)]  # 14 aliases
    f = write(tmp_path, "\n".join(rows) + "\n")
    assert "aliases expand the file beyond 10000 nodes" in refusal(load_yaml, f)
    ok = write(tmp_path, "\n".join(rows[:6]) + "\n", "ok.yaml")  # 100 * 2**5 = 3200 leaves
    assert len(load_yaml(ok)["a5"]) == 2


def test_recursive_alias_refused(tmp_path: Path) -> None:
    for text in ("a: &r [1, *r]\n", "a: &r {b: *r}\n"):
        assert "recursive structure" in refusal(load_yaml, write(tmp_path, text))


def test_merge_keys_still_work(tmp_path: Path) -> None:
    f = write(tmp_path, "base: &b {k1: 1, k2: 2}\nc:\n  <<: *b\n  k1: 3\n")
    assert load_yaml(f)["c"] == {"k1": 3, "k2": 2}  # an explicit key overrides a merged one


def test_mission_with_anchors_loads(tmp_path: Path) -> None:
    text = demo_with("  adaptation:\n    gamma1: 0.8",
                     "  adaptation:\n    gamma1: 0.8\n    lambda2: &lam [0.01, 0.01, 0.01]")
    text = text.replace("    lambda2: [0.01, 0.01, 0.01]\n", "")
    text = text.replace("    lambda1: [0.01, 0.01, 0.01]", "    lambda1: *lam")
    m = load_mission(write(tmp_path, text))
    assert m.controller.lambda1 == (0.01, 0.01, 0.01)


# 2. duplicate keys ---------------------------------------------------------

def test_duplicate_top_level_key_names_both_lines(tmp_path: Path) -> None:
    text = DEMO_TEXT + "safety:\n  action: hold\n"
    f = write(tmp_path, text)
    a, b = line_of(text, "safety:"), line_of(text, "safety:", 2)
    with pytest.raises(ConfigError) as ei:
        load_mission(f)
    assert str(ei.value) == f"{f}: safety = <duplicate>: key appears twice, lines {a} and {b}"
    assert ei.value.key == "safety"


def test_duplicate_key_paths(tmp_path: Path) -> None:
    cases = [
        ("a:\n  b:\n    c: 1\n    c: 2\n", "a.b.c = <duplicate>: key appears twice, lines 3 and 4"),
        ("x:\n  - k: 1\n  - k: 1\n    k: 2\n", "x[1].k = <duplicate>: key appears twice, lines 3 "
                                             "and 4"),
        ("a: {k: 1, k: 2}\n", "a.k = <duplicate>: key appears twice, lines 1 and 1"),
        ("a:\n  1: x\n  0x1: y\n", "a.1 = <duplicate>: key appears twice, lines 2 and 3"),
        ("b: &b {k: 1}\nc:\n  <<: *b\n  j: 2\n  j: 3\n",
         "c.j = <duplicate>: key appears twice, lines 4 and 5"),
    ]
    for text, want in cases:
        msg = refusal(load_yaml, write(tmp_path, text))
        assert want in msg, (text, msg)


# 3. the file itself -----------------------------------------------------------

def test_size_cap_boundary(tmp_path: Path) -> None:
    body = DEMO_TEXT.encode()
    pad = MIB - len(body) - 1
    f = tmp_path / "at_cap.yaml"
    f.write_bytes(body + b"#" + b"x" * (pad - 1) + b"\n")
    assert f.stat().st_size == MIB
    assert load_mission(f).name == "demo"
    f.write_bytes(body + b"#" + b"x" * pad + b"\n")
    msg = refusal(load_mission, f)
    assert f"<file> = '{MIB + 1} bytes': is larger than the {MIB} bytes (1 MiB)" in msg


@pytest.mark.timeout(30)
def test_fifo_refused_without_opening(tmp_path: Path) -> None:
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs here")
    f = tmp_path / "pipe.yaml"
    os.mkfifo(f)
    out: list[BaseException] = []

    def load() -> None:
        try:
            load_yaml(f)
        except ConfigError as exc:
            out.append(exc)

    t = threading.Thread(target=load, daemon=True)
    t.start()
    t.join(10)
    if t.is_alive():  # blocked in open(): release it with a writer, then fail
        fd = os.open(f, os.O_WRONLY | os.O_NONBLOCK)
        os.close(fd)
        t.join(10)
        pytest.fail("load_yaml waited on a FIFO")
    assert out and "is a FIFO (named pipe), not a regular file: not read" in str(out[0])


def test_device_directory_missing_are_one_line(tmp_path: Path) -> None:
    dev = tmp_path / "dev.yaml"
    dev.symlink_to("/dev/null")
    assert "is a device, not a regular file" in refusal(load_mission, dev)
    assert "is a directory, not a config file" in refusal(load_mission, tmp_path)
    assert "file not found" in refusal(load_mission, tmp_path / "nope.yaml")
    inside_file = write(tmp_path, "a: 1\n") / "x.yaml"  # a path through a regular file
    assert "cannot be read" in refusal(load_mission, inside_file)


# 4. bounded, one-line messages ----------------------------------------------------

def test_config_error_quotes_a_bounded_prefix() -> None:
    t0 = time.monotonic()
    msg = str(ConfigError("f.yaml", "k", "x" * 5_000_000, "must be short"))
    assert msg == f"f.yaml: k = '{'x' * 79}... (5000000 chars): must be short"
    big = str(ConfigError("f.yaml", "k", list(range(1_000_000)), "no"))
    assert big.startswith("f.yaml: k = [0, 1, 2,") and "... (1000000 items): no" in big
    assert len(big) < 150
    nested: list = []
    for _ in range(100_000):  # far deeper than repr() could go
        nested = [nested]
    assert "[[[[" in str(ConfigError("f.yaml", "k", nested, "no"))
    assert time.monotonic() - t0 < 30.0  # a hang, not a speed: speed is benchmarked


def test_config_error_small_values_unchanged() -> None:
    for v, shown in ((0.9, "0.9"), ([0.0, 0.0, 2.0], "[0.0, 0.0, 2.0]"), ("torq", "'torq'"),
                     ({"k1": 1}, "{'k1': 1}"), (None, "None"), (True, "True"), ((1,), "(1,)")):
        assert str(ConfigError("f", "k", v, "a")) == f"f: k = {shown}: a"


def test_config_error_is_one_line() -> None:
    msg = str(ConfigError("dir\nf.yaml", "a\u2028b", "x\ny\r\x85", "allowed\nhere\x1b"))
    assert msg.splitlines() == [msg]
    assert "dir\\nf.yaml" in msg and "a\\u2028b" in msg and "allowed\\nhere\\x1b" in msg
    long_key = str(ConfigError("f", "k" * 100_000, 1, "a" * 100_000))
    assert len(long_key) < 1500 and "(100000 chars)" in long_key


def test_huge_value_in_file_gives_short_message(tmp_path: Path) -> None:
    f = write(tmp_path, demo_with("k1: 5.0", 'k1: "' + "y\\n" * 300_000 + '"'))  # YAML: y, newline
    msg = refusal(load_mission, f)
    assert len(msg) < 400 and "(600000 chars)" in msg and "controller.k1 = 'y\\ny" in msg


# 5. encodings -----------------------------------------------------------------

def test_encodings(tmp_path: Path) -> None:
    f = tmp_path / "m.yaml"
    for data, want in (
        (demo_with("name: demo", "name: d\xe9mo").encode("latin-1"),
         "<file> = 'byte 0xe9, line 5, column 8': is not UTF-8 text"),
        (DEMO_TEXT.encode("utf-16"), "is not UTF-8 text (it is UTF-16)"),
        (DEMO_TEXT.encode("utf-16-be"), "contains NUL bytes"),
        (DEMO_TEXT.encode("utf-32"), "is not UTF-8 text (it is UTF-32)"),
        (b"\x7fELF\x02\x01\x01\x00" + bytes(100), "contains NUL bytes"),
        (b"name: \xff\xfe\n", "is not UTF-8 text"),
    ):
        f.write_bytes(data)
        assert want in refusal(load_mission, f), want


def test_utf8_with_bom_and_non_ascii_accepted(tmp_path: Path) -> None:
    f = tmp_path / "m.yaml"
    f.write_bytes(b"\xef\xbb\xbf" + demo_with("name: demo", "name: d\xe9mo \u2708").encode())
    assert load_mission(f).name == "d\xe9mo \u2708"


# 6. nesting -------------------------------------------------------------------

def test_depth_boundary(tmp_path: Path) -> None:
    # the top mapping, 48 lists and the scalar: 50 levels
    ok = write(tmp_path, "x: " + "[" * 48 + "1" + "]" * 48 + "\n", "ok.yaml")
    v = load_yaml(ok)["x"]
    for _ in range(48):
        v = v[0]
    assert v == 1
    bad = write(tmp_path, "x: " + "[" * 49 + "1" + "]" * 49 + "\n", "bad.yaml")
    assert "nests lists and mappings deeper than 50 levels" in refusal(load_yaml, bad)
    assert "deeper than 50 levels" in refusal(load_yaml, write(tmp_path, deep_map(60)))


def test_very_deep_nesting_is_not_a_recursion_error(tmp_path: Path) -> None:
    for text in ("x: " + "[" * 100_000 + "]" * 100_000 + "\n",
                 "x: " + "{a: " * 100_000 + "1" + "}" * 100_000 + "\n",
                 "x: " + "- " * 20_000 + "1\n"):
        assert "nest" in refusal(load_yaml, write(tmp_path, text))


def test_aliases_cannot_nest_past_the_depth_cap(tmp_path: Path) -> None:
    msg = refusal(load_yaml, write(tmp_path, alias_chain()))
    assert "deeper than 50 levels once alias *a0 is expanded" in msg


# 7. numbers -------------------------------------------------------------------

@pytest.mark.parametrize(("old", "new", "key", "why"), [
    ("k1: 5.0", "k1: 1" + "0" * 400, "controller.k1 = 1000", "too large for a number"),
    ("k1: 5.0", "k1: -1" + "0" * 400, "controller.k1 = -1000", "too large for a number"),
    ("k1: 5.0", "k1: 1" + "0" * 5000, "controller.k1 = <integer literal", "(0, 1000]"),
    ("k1: 5.0", "k1: 1e400", "controller.k1 = inf", "not finite"),
    ("k1: 5.0", "k1: -1.0e+400", "controller.k1 = -inf", "not finite"),
    ("k1: 5.0", "k1: .nan", "controller.k1 = nan", "not finite"),
    ("target_sysid: 1", "target_sysid: 1" + "0" * 400, "link.target_sysid = 1000",
     "an integer in [1, 255]"),
    ("b_hat_m_s2: [0.0, 0.0, 0.0]", "b_hat_m_s2: [0.0, 1" + "0" * 400 + ", 0.0]",
     "controller.initial.b_hat_m_s2[1] = 1000", "too large for a number"),
    ("type: lissajous", "type: polynomial\n  waypoints_ned_m: [[0, 0, 0], [1, 1" + "0" * 400
     + ", 0]]\n  times_s: [0, 1]", "trajectory.waypoints_ned_m[1][1] = 1000",
     "finite number (m) (too large for a number)"),
])
def test_huge_and_non_finite_numbers(tmp_path: Path, old: str, new: str, key: str,
                                     why: str) -> None:
    text = demo_with(old, new)
    if "polynomial" in new:  # drop the lissajous keys the polynomial does not have
        text = text.split("trajectory:")[0] + "trajectory:\n  " + new + "\n"
    msg = refusal(load_mission, write(tmp_path, text))
    assert key in msg and why in msg, msg
    assert len(msg) < 400, msg


def test_long_number_literals_are_not_converted(tmp_path: Path) -> None:
    t0 = time.monotonic()
    for lit in ("1" + ":59" * 300_000, "9" * 900_000, "0x" + "f" * 900_000, "1." + "5" * 900_000):
        msg = refusal(load_mission, write(tmp_path, demo_with("k1: 5.0", f"k1: {lit}")))
        assert "literal of" in msg and "too long to convert" in msg, msg
    assert time.monotonic() - t0 < 60.0  # a hang, not a speed: speed is benchmarked


def test_constructor_errors_are_one_line(tmp_path: Path) -> None:
    for new, want in (("k1: !!float abc", "cannot read 'abc' as float"),
                      ("k1: !!int 1.5", "cannot read '1.5' as int"),
                      ("k1: !!bool maybe", "cannot read 'maybe' as bool"),
                      ("k1: !!timestamp soon", "cannot read 'soon' as timestamp"),
                      ("k1: 2024-02-30", "day is out of range for month"),
                      ("k1: !include other.yaml", "could not determine a constructor")):
        msg = refusal(load_mission, write(tmp_path, demo_with("k1: 5.0", new)))
        assert "<yaml> = 'line 26, column" in msg and want in msg, msg


# 8. YAML 1.1 quirks -------------------------------------------------------------------

def test_yaml12_exponent_floats(tmp_path: Path) -> None:
    text = demo_with("k1: 5.0", "k1: 5e0")
    text = text.replace("rate_hz: 250", "rate_hz: 1E3").replace("k2: 3.0", "k2: 1.5e1")
    text = text.replace("delta: 0.2", "delta: 2e-1").replace("k3: 4.0", "k3: +4.0E+0")
    m = load_mission(write(tmp_path, text))
    assert (m.controller.k1, m.rate_hz, m.controller.k2, m.controller.delta, m.controller.k3) \
        == (5.0, 1000.0, 15.0, 0.2, 4.0)
    d = load_yaml(write(tmp_path, "a: 1\nb: 1e\nc: e5\nd: 1_000\ne: '5e0'\nf: 1.0\n"))
    assert d == {"a": 1, "b": "1e", "c": "e5", "d": 1000, "e": "5e0", "f": 1.0}
    assert type(d["a"]) is int


def test_bool_for_a_choice_key(tmp_path: Path) -> None:
    # 'off' is one of the choices: an unquoted off means it
    m = load_mission(write(tmp_path, demo_with("latency_compensation: auto",
                                               "latency_compensation: off")))
    assert m.latency_compensation == "off"
    msg = refusal(load_mission, write(tmp_path, demo_with("mode: hold", "mode: off")))
    assert "controller.yaw.mode = False: must be one of 'none', 'hold', 'track' " \
           "(YAML reads an unquoted no/off/false as false: quote it)" in msg
    msg = refusal(load_mission, write(tmp_path, demo_with("output: rate", "output: on")))
    assert "controller.output = True" in msg and "yes/on/true as true: quote it" in msg
    msg = refusal(load_mission, write(tmp_path, demo_with("autopilot: auto", "autopilot: no")))
    assert "autopilot = False" in msg and "quote it" in msg


def test_bool_or_number_for_a_string_key(tmp_path: Path) -> None:
    msg = refusal(load_mission, write(tmp_path, demo_with("name: demo", "name: yes")))
    assert "name = True: must be a string (YAML reads an unquoted yes/on/true" in msg
    msg = refusal(load_mission, write(tmp_path, demo_with("name: demo", "name: 2024-05-01")))
    assert "YAML read a date: quote it" in msg
    msg = refusal(load_mission, write(tmp_path, demo_with("name: demo", "name: 1e3")))
    assert "name = 1000.0" in msg and "YAML read a number: quote it" in msg


def test_text_for_a_number_says_what_was_read(tmp_path: Path) -> None:
    for new, want in (("k1: five", "controller.k1 = 'five': must be a number in (0, 1000] "
                                   "(YAML read text, not a number)"),
                      ("k1: 5,5", "decimal point, not a comma"),
                      ("k1: '5.5'", "is it quoted?"),
                      ("k1:", "controller.k1 = None: must be a number in (0, 1000] (YAML read "
                              "null"),
                      ("k1: yes", "as a boolean"),
                      ("k1: [5]", "(YAML read a list)")):
        msg = refusal(load_mission, write(tmp_path, demo_with("k1: 5.0", new)))
        assert want in msg, (new, msg)


# 9. not a mapping ----------------------------------------------------------------------

def test_top_level_not_a_mapping(tmp_path: Path) -> None:
    for text, want in (("- 1\n- 2\n", "<top level> = [1, 2]: must be a mapping of keys"),
                       ("42\n", "<top level> = 42: must be a mapping"),
                       ("'text'\n", "<top level> = 'text': must be a mapping"),
                       ("", "<top level> = None: the file holds no YAML document"),
                       ("# only\n\n# comments\n", "holds no YAML document"),
                       ("---\n...\n", "<top level> = None: the document is empty (null)"),
                       ("~\n", "the document is empty (null)")):
        assert want in refusal(load_mission, write(tmp_path, text)), text


def test_bundled_missions_still_load() -> None:
    for f in sorted(DEMO.parent.glob("*.yaml")):
        load_mission(f)
