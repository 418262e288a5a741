"""Shared test fixtures: the shared flight logs are referenced by path, never copied."""

from __future__ import annotations

from pathlib import Path

import numpy as np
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


def fd_jacobian(f, x, h=1e-6):
    """Central finite-difference Jacobian of f at x (the tests' check on every analytic
    Jacobian)."""
    x = np.asarray(x, float)
    f0 = np.asarray(f(x))
    j = np.zeros((f0.size, x.size))
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx[i] = h
        j[:, i] = (np.asarray(f(x + dx)) - np.asarray(f(x - dx))) / (2 * h)
    return j


@pytest.fixture(scope="session")
def faulty_vsqp(tmp_path_factory):
    """A simulated VSQP flight with a GNSS and an RPM fault (exclusions, re-admission),
    for the tests that hold the compiled filter step equal to the Python one."""
    from synthair_companion.sim import SimConfig, simulate_to_files

    log = tmp_path_factory.mktemp("faulty_vsqp") / "vsqp.tlog"
    simulate_to_files(SimConfig("vsqp-transition", seed=5, duration_s=140.0,
                                faults=["gnss-zero@45/8", "rpm-zero@75/6"]), log)
    return log
