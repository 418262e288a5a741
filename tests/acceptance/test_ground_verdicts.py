"""No pitot verdict on the ground (issue 17). Two healthy simulated VSQP flights whose
touchdown raised ``high`` 0.6 and 1.1 s after the wheels touched (the pitot reading
the wind over a vehicle at rest, the force model reading the ground reaction): with
the takeoff detector's ``near_ground`` (the autopilot reports LANDING and the vehicle
is below the takeoff height) no pitot event at all; with it ignored, the event comes
back, so the rule is what removes it. Every shipped scenario at seeds 1-12 is counted
by ``benchmarks/bench_ground_verdicts.py`` (``make bench``)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from synthair_companion.core.takeoff import TakeoffDetector
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile


def _pitot_events(tlog) -> list:
    prof = load_profile("vsqp")
    mp = MonitoredPipeline(prof)
    process_tlog(tlog, prof, pipeline=mp, keep_results=False)
    return [e for e in mp.events if e.kind == "pitot_fault" and e.state == "detected"]


def _touchdown_s(truth) -> float:
    rows = list(csv.DictReader(open(truth)))
    t = np.array([float(r["t_s"]) for r in rows])
    in_air = np.array([r["in_air"] == "1" for r in rows])
    return float(t[1:][in_air[:-1] & ~in_air[1:]][-1])


@pytest.mark.parametrize("seed", [3, 4])
def test_no_pitot_verdict_after_touchdown(default_flight, seed, monkeypatch):
    tlog, truth = default_flight("vsqp-transition", seed)
    assert _pitot_events(tlog) == []
    monkeypatch.setattr(TakeoffDetector, "near_ground",
                        property(lambda self: not self.in_air))  # the rule ignored
    ignored = _pitot_events(tlog)
    assert [e.criterion for e in ignored] == ["high"]
    assert 0.0 < ignored[0].t_s - _touchdown_s(truth) < 2.0
