"""The product as installed, not as checked out: a wheel built from this tree, installed
(not editable) into fresh venvs, used from a directory outside the repository.

* the full install: ``offboard init``, ``offboard check`` on a bundled example and
  ``offboard demo`` work from anywhere (configs are package data);
* the companion install: only the vehicle app's runtime dependencies (no matplotlib):
  ``python -m offboard check`` works, and importing every vehicle module loads nothing
  of ``sitl``, ``offboard_lab`` or matplotlib.

Slow (one venv, companion first, then ``[sim]`` added; pip reuses its cache).
"""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
RUNTIME_DEPS = ["pymavlink>=2.4.40", "numpy>=1.24", "scipy>=1.10", "pyyaml>=6.0",
                "pyserial>=3.5"]

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def _run(cmd: list[str], cwd: Path, timeout: float = 600.0) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    assert p.returncode == 0, f"{cmd}: exit {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
         cwd=out)
    (whl,) = out.glob("offboard-*.whl")
    return whl


def _venv(path: Path) -> Path:
    venv.EnvBuilder(with_pip=True).create(path)
    return path / "bin" / "python"


def _has_matplotlib(py: Path) -> bool:
    probe = "import importlib.util, sys; sys.exit(importlib.util.find_spec('matplotlib') is None)"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(py), "-c", probe], env=env).returncode == 0


def _companion_install(base: Path, wheel: Path) -> Path:
    """A fresh venv with the runtime deps and the wheel without its deps."""
    py = _venv(base / "venv")
    _run([str(py), "-m", "pip", "install", "-q", *RUNTIME_DEPS], cwd=base)
    _run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(wheel)], cwd=base)
    return py


@pytest.fixture(scope="module")
def companion_venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One venv for both tests (a venv and numpy/scipy cost seconds each): the companion
    install, which the full test then extends with ``[sim]``."""
    return _companion_install(tmp_path_factory.mktemp("venv"), wheel)


def test_companion_install_needs_no_simulator(companion_venv: Path, wheel: Path,
                                              tmp_path: Path) -> None:
    py = companion_venv
    if _has_matplotlib(py):  # the full test ran first and added [sim]: a venv of its own
        py = _companion_install(tmp_path, wheel)
    work = tmp_path / "elsewhere"
    work.mkdir()
    _run([str(py), "-m", "offboard", "init", "cfg"], cwd=work)
    chk = _run([str(py), "-m", "offboard", "check", "cfg/missions/demo.yaml"], cwd=work)
    assert "verdict: OK" in chk.stdout
    probe = (
        "import importlib, pkgutil, sys, offboard\n"
        "for m in pkgutil.walk_packages(offboard.__path__, 'offboard.'):\n"
        "    if m.name != 'offboard.__main__':\n"
        "        importlib.import_module(m.name)\n"
        "bad = sorted(n for n in sys.modules if n.split('.')[0] in "
        "('sitl', 'offboard_lab', 'matplotlib'))\n"
        "assert not bad, bad\n"
        "import importlib.util\n"
        "assert importlib.util.find_spec('matplotlib') is None\n"
        "print('ok', len([n for n in sys.modules if n.startswith('offboard')]))\n")
    out = _run([str(py), "-c", probe], cwd=work)
    assert out.stdout.startswith("ok"), out.stdout


def test_full_install_works_from_anywhere(companion_venv: Path, wheel: Path,
                                         tmp_path: Path) -> None:
    py = companion_venv
    _run([str(py), "-m", "pip", "install", "-q", f"{wheel}[sim]"], cwd=tmp_path)
    work = tmp_path / "elsewhere"
    work.mkdir()
    exe = str(py.parent / "offboard")
    init = _run([exe, "init", "cfg"], cwd=work)
    assert (work / "cfg" / "missions" / "demo.yaml").exists(), init.stdout
    assert (work / "cfg" / "plants" / "demo.yaml").exists()
    chk = _run([exe, "check", "cfg/missions/demo.yaml"], cwd=work)
    assert "verdict: OK" in chk.stdout
    demo = _run([exe, "demo", "--out", "demo"], cwd=work, timeout=600)
    assert "completed" in demo.stdout, demo.stdout
    assert (work / "demo" / "summary.json").exists() and (work / "demo" / "top_view.png").exists()
