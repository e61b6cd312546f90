"""Test selection: the flights (processes over loopback, offline closed loops of whole
missions, fresh venvs) are marked ``slow``, so ``pytest -m "not slow"`` runs the pure
and config tests alone in well under a minute. Every test has a timeout (pyproject's
``timeout``; a module may set a longer one)."""

from __future__ import annotations

import os

import pytest

# modules whose every test flies (or installs); the rest are fast unless marked
SLOW_MODULES = frozenset({
    "test_e2e", "test_logs_survive", "test_safety", "test_signing", "test_fuzz",
    "test_faults", "test_sitl_link", "test_sitl_mavsdk", "test_closed_loop", "test_install",
})


@pytest.fixture(autouse=True, scope="session")
def _signing_state_in_a_temporary_dir(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Signing timestamps are kept per key under $XDG_STATE_HOME/offboard (the app and the
    SITL, like ArduPilot, keep them across restarts): tests keep theirs out of $HOME."""
    os.environ["XDG_STATE_HOME"] = str(tmp_path_factory.mktemp("xdg_state"))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.module is not None and item.module.__name__.rsplit(".", 1)[-1] in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
