"""Issue 18's hostile-input budget (tools/hostile.py, also in ``make bench``): the real
flight replayed at 4x into the daemon (its datagram entry, its housekeeping, our clock),
clean and under 200,000 garbage and replayed datagrams from another port, NaN, inf and
1e30 fields, clock jumps both ways and a 10 kHz ATTITUDE spell from the autopilot's own
address and system id. About 12 s."""

from __future__ import annotations

import logging

import pytest
from conftest import load_tool


@pytest.fixture(scope="module")
def runs():
    hostile = load_tool("hostile")
    logging.getLogger("synthair").setLevel(logging.ERROR)
    try:
        clean = hostile.run("")
        foreign = hostile.run("foreign")
        attacked = hostile.run("all")
    finally:
        logging.getLogger("synthair").setLevel(logging.NOTSET)
    return hostile, clean, foreign, attacked


def test_the_hostile_input_budget(runs):
    hostile, clean, foreign, attacked = runs
    got = hostile.compare(clean, foreign, attacked)
    b = hostile.BUDGET
    assert got["false_pitot_fail"] <= b["false_pitot_fail"]
    assert got["garbage_sensor_faults"] <= b["garbage_sensor_faults"], [
        (e.kind, e.criterion) for e in hostile._new_sensor_faults(clean, foreign)]
    assert got["airspeed_hz"] >= b["airspeed_hz"]
    assert got["command_long"] <= b["command_long"]
    assert got["estimate_error_mps"] <= b["estimate_error_mps"]
    assert got["steps_compared"] >= 0.85 * got["steps_clean"]  # the flood spell excluded


def test_the_attacks_were_seen_and_counted(runs):
    _, clean, foreign, attacked = runs
    c = attacked.health["counters"]
    assert c["session_foreign_source"] > 50_000  # the replayed frames from another port
    assert c["bad_frames"] > 10_000  # the garbage
    assert c["session_flood_spells"] >= 1 and c["session_flooded"] > 9_000
    assert attacked.health["rejected"]["time jump"] > 0
    assert attacked.health["autopilot"]["reboots"] == 0  # no frame made a reboot
    assert foreign.health["autopilot"]["system_id"] == clean.health["autopilot"]["system_id"]
