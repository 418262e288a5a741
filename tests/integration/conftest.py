"""Integration tests against real peers: ArduPilot SITL (sitl.py).

Most of them time a daemon, a replay or a simulator against the wall clock, so
``make test`` runs them apart from the CPU-bound tests (``-m alone``), two files at a
time: between them they use about 40 % of one core, and every port is their own
(ephemeral, or a SITL instance of its own: sitl.py, test_sitl_msp.py). The few that
time nothing (start-up imports, configuration errors, unit files) carry
``@pytest.mark.concurrent`` and run in the parallel pass with tests/unit and
tests/acceptance (``-m "not alone"``); every other test here is marked ``alone``.
Unmarked means alone: a new test that waits on the clock needs no marker."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sitl import HOW_TO_GET, sitl_binary  # noqa: E402


def pytest_collection_modifyitems(config, items):
    here = Path(__file__).resolve().parent
    for item in items:
        if here in Path(item.fspath).resolve().parents and \
                item.get_closest_marker("concurrent") is None:
            item.add_marker(pytest.mark.alone)


@pytest.fixture(scope="session")
def arduplane() -> Path:
    """The ArduPlane SITL binary; the test skips, saying how to get one, without it."""
    binary = sitl_binary()
    if binary is None:
        pytest.skip(HOW_TO_GET)
    return binary


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels() -> None:
    """The compiled kernels ready before any test times a daemon: with a cold numba
    cache (a fresh clone, or any source changed: compiled.py) compiling them takes
    25-50 s, which the tests' time limits (20-40 s per daemon run) do not allow for."""
    from synthair_companion.service.warmup import prime_compiled_paths

    prime_compiled_paths()
