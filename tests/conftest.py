"""Shared test fixtures: the shared flight logs are referenced by path, never copied."""

from __future__ import annotations

from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ALFA = DATA / "alfa_carbonz_2018-07-18_engine_failure.tlog"
SITL_PLANE = DATA / "arduplane_sitl_plane_wind8.tlog"
SITL_QUADPLANE = DATA / "arduplane_sitl_quadplane_wind4.tlog"
SITL_VTOL = DATA / "arduplane_quadplane_sitl_vtol.tlog"
#: The engine fails 116.3 s into the real flight (shared/data/README.md).
ALFA_ENGINE_FAILURE_S = 116.3


def pytest_configure(config):
    if not ALFA.exists():
        raise pytest.UsageError(f"shared flight logs not found at {DATA}")
