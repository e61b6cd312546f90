"""The layout of docs/architecture.md, checked on the source: which module may import
what, no import cycle, the pure core without clocks and sockets, modules of a readable
size. Static (ast), so it is fast and sees lazy imports inside functions too."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("offboard", "sitl", "offboard_lab")

# modules that are the pure core: no clock, no sockets, no pymavlink of their own
PURE = ("offboard.types", "offboard.geometry", "offboard.thrustcurve", "offboard.trajectory",
        "offboard.control", "offboard.mission", "offboard.preflight", "offboard.summary",
        "offboard.design", "sitl.actuators",
        "offboard.record", "sitl.dynamics", "sitl.rate_loop", "sitl.autopilot")
IMPURE_IMPORTS = ("time", "socket", "select", "signal", "subprocess", "threading")
# the only places allowed to import pymavlink
PYMAVLINK_OK = ("offboard.link", "sitl.server")
# cohesive modules allowed over MAX_LINES (each says why in its docstring)
MAX_LINES = 520
LONG_OK = {"offboard.mission.fsm", "offboard.trajectory", "offboard.config.mission",
           "offboard_lab.campaign.spec",
           "offboard.control.backstepping", "sitl.server", "sitl.autopilot"}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            rel = f.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = f
    return out


MODULES = _modules()


def _imports(path: Path, runtime_only: bool = False) -> set[str]:
    """Every module name imported anywhere in ``path`` (``runtime_only``: module level,
    outside ``if TYPE_CHECKING``)."""
    tree = ast.parse(path.read_text())
    names: set[str] = set()

    def visit(node: ast.AST, top: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            if isinstance(child, ast.Import) and (top or not runtime_only):
                names.update(a.name for a in child.names)
            elif isinstance(child, ast.ImportFrom) and child.module and child.level == 0 \
                    and (top or not runtime_only):
                names.add(child.module)
                names.update(f"{child.module}.{a.name}" for a in child.names)
            inner = top and not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                   ast.ClassDef))
            visit(child, inner)

    visit(tree, True)
    return names


def _is(name: str, prefixes: tuple[str, ...] | str) -> bool:
    if isinstance(prefixes, str):
        prefixes = (prefixes,)
    return any(name == p or name.startswith(p + ".") for p in prefixes)


@pytest.mark.parametrize("mod", sorted(MODULES))
def test_imports_point_one_way(mod: str) -> None:
    """offboard imports neither sitl nor offboard_lab; sitl does not import offboard_lab."""
    imported = _imports(MODULES[mod])
    if _is(mod, "offboard"):
        bad = sorted(n for n in imported if _is(n, ("sitl", "offboard_lab", "matplotlib")))
    elif _is(mod, "sitl"):
        bad = sorted(n for n in imported if _is(n, ("offboard_lab", "matplotlib")))
    else:
        bad = []
    assert not bad, f"{mod} imports {bad}"


@pytest.mark.parametrize("mod", sorted(MODULES))
def test_only_the_link_imports_pymavlink(mod: str) -> None:
    if _is(mod, PYMAVLINK_OK):
        return
    bad = sorted(n for n in _imports(MODULES[mod]) if _is(n, "pymavlink"))
    assert not bad, f"{mod} imports {bad}"


@pytest.mark.parametrize("mod", sorted(m for m in MODULES if _is(m, PURE)))
def test_pure_core_reads_no_clock_and_opens_no_socket(mod: str) -> None:
    bad = sorted(n for n in _imports(MODULES[mod]) if _is(n, IMPURE_IMPORTS))
    assert not bad, f"{mod} imports {bad}"


def test_no_import_cycle() -> None:
    """Module-level imports among our modules form no cycle."""
    graph = {m: {n for n in _imports(f, runtime_only=True) if n in MODULES and n != m}
             for m, f in MODULES.items()}
    state: dict[str, int] = {}

    def dfs(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in graph[m]:
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*path, m, n]))
            if n not in state:
                dfs(n, [*path, m])
        state[m] = 2

    for m in graph:
        if m not in state:
            dfs(m, [])


@pytest.mark.parametrize("mod", sorted(MODULES))
def test_module_size(mod: str) -> None:
    n = len(MODULES[mod].read_text().splitlines())
    assert n <= MAX_LINES or mod in LONG_OK, f"{mod}: {n} lines"


def test_long_modules_say_why() -> None:
    for mod in sorted(LONG_OK):
        doc = ast.get_docstring(ast.parse(MODULES[mod].read_text())) or ""
        assert "cohesive" in doc.lower() or "one file" in doc.lower(), mod
