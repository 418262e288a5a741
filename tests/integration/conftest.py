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
