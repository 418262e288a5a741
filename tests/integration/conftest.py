"""Integration tests against real peers: ArduPilot SITL (sitl.py).

Most of them time a daemon, a replay or a simulator against the wall clock, so
``make test`` runs them apart from the CPU-bound tests (``-m alone``), two at a time
(``--dist loadgroup``: a file, or one SITL flight): between them they use about 40 %
of one core, and every port is their own (ephemeral, or a SITL instance of its own:
sitl.py, test_sitl_msp.py). The few that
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
    """Unmarked tests here are ``alone``. For ``--dist loadgroup`` a file's tests are one
    group (they share module fixtures), except the SITL flights: each is its own group
    on an instance of its worker's (sitl.py). The longest groups come first
    (:data:`LONGEST`), so that the two workers finish together."""
    here = Path(__file__).resolve().parent
    ours = [item for item in items if here in Path(item.fspath).resolve().parents]
    for item in ours:
        if item.get_closest_marker("concurrent") is None:
            item.add_marker(pytest.mark.alone)
        flight = "arduplane" in getattr(item, "fixturenames", ())
        item.add_marker(pytest.mark.xdist_group(item.nodeid if flight
                                                else Path(item.fspath).name))
    group_of = {item: mark.kwargs.get("name", mark.args[0] if mark.args else "")
                for item in ours for mark in item.iter_markers("xdist_group")}
    rank = {item: -LONGEST.get(group_of[item].split("::")[-1].split("/")[-1], 0.0)
            for item in ours}
    first = sorted(ours, key=lambda item: rank[item])  # stable: file order kept
    others = [item for item in items if item not in rank]
    items[:] = first + others


#: rough wall seconds of the longest groups (pytest --durations, this machine), so that
#: ``--dist loadgroup``, which hands each worker its next two groups, gets them longest
#: first; only the order matters, and a missing name only comes later
LONGEST = {
    "test_quadplane_every_phase_no_false_alarm_and_blocked_pitot_replaced": 57.0,
    "test_plane_slow_drift_is_caught_before_4_mps": 35.0,
    "test_plane_blocked_pitot_flies_on_the_synthetic_airspeed": 28.0,
    "test_msp_airspeed_follows_syn_aspd": 21.0,
    "test_daemon.py": 45.0, "test_demo.py": 30.0, "test_service_acceptance.py": 23.0,
    "test_zenoh.py": 22.0, "test_daemon_footprint.py": 12.0, "test_replay.py": 6.0,
}


@pytest.fixture(scope="session")
def arduplane() -> Path:
    """The ArduPlane SITL binary; the test skips, saying how to get one, without it."""
    binary = sitl_binary()
    if binary is None:
        pytest.skip(HOW_TO_GET)
    return binary
