"""Integration tests against real peers: ArduPilot SITL (sitl.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sitl import HOW_TO_GET, sitl_binary  # noqa: E402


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
