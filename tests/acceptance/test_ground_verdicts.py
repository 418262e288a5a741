"""No pitot verdict on the ground (issue 17). Two healthy simulated VSQP flights whose
touchdown raised ``high`` 0.6 and 1.1 s after the wheels touched (the pitot reading
the wind over a vehicle at rest, the force model reading the ground reaction): with
the takeoff detector's ``near_ground`` (the autopilot reports LANDING and the vehicle
is below the takeoff height) no pitot event and no verdict there; with it ignored,
those samples are judged with the residual beyond ``high``'s threshold. Every shipped
scenario at seeds 1-12 is counted by ``benchmarks/bench_ground_verdicts.py``
(``make bench``)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from synthair_companion.core.takeoff import TakeoffDetector
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile


def _pitot_events(tlog) -> tuple[list, list]:
    """The pitot events, and (time, suspension reason, filtered residual) per sample."""
    prof = load_profile("vsqp")
    mp = MonitoredPipeline(prof)
    trace = []
    sample = mp.pitot.sample

    def traced(t_s, pitot_tas, syn, rx_s=None):
        ev = sample(t_s, pitot_tas, syn, rx_s)
        trace.append((t_s, mp.pitot.suspended_reason, mp.pitot.res.value))
        return ev

    mp.pitot.sample = traced
    process_tlog(tlog, prof, pipeline=mp, keep_results=False)
    return [e for e in mp.events if e.kind == "pitot_fault" and e.state == "detected"], trace


def _touchdown_s(truth) -> float:
    rows = list(csv.DictReader(open(truth)))
    t = np.array([float(r["t_s"]) for r in rows])
    in_air = np.array([r["in_air"] == "1" for r in rows])
    return float(t[1:][in_air[:-1] & ~in_air[1:]][-1])


@pytest.mark.parametrize("seed", [3, 4])
def test_no_pitot_verdict_after_touchdown(default_flight, seed, monkeypatch):
    """With the rule ignored the samples after touchdown are judged, with the residual
    beyond ``high``'s 5.5 m/s (which raised ``high`` before ``high`` asked which of
    pitot and estimate moved: both rules now keep this event away)."""
    tlog, truth = default_flight("vsqp-transition", seed)
    td = _touchdown_s(truth)
    events, trace = _pitot_events(tlog)
    assert events == []
    after = [(reason, rf) for t, reason, rf in trace if 0.3 < t - td < 2.0]
    assert after and all(reason is not None for reason, _ in after)
    monkeypatch.setattr(TakeoffDetector, "near_ground",
                        property(lambda self: not self.in_air))  # the rule ignored
    _, ignored = _pitot_events(tlog)
    judged = [abs(rf) for t, reason, rf in ignored if 0.0 < t - td < 2.0 and reason is None]
    assert judged and max(judged) > 5.5
