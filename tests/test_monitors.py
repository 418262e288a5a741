"""Fault monitoring on the real flight with faults injected into the tlog (issue 3)."""

from __future__ import annotations

import pytest
from conftest import ALFA, ALFA_ENGINE_FAILURE_S, SITL_PLANE, SITL_QUADPLANE

from synthair_companion.faults import parse_fault, rewrite_tlog
from synthair_companion.mavlink.tlog import iter_tlog
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile

ONSETS = (30.0, 45.0, 60.0, 75.0, 90.0, 100.0)
T0 = next(iter_tlog(ALFA)).rx_s  # fault times count from the file's first record


def _events(log, end=ALFA_ENGINE_FAILURE_S + 10, profile="kinematic"):
    prof = load_profile(profile)
    mp = MonitoredPipeline(prof)
    process_tlog(log, prof, end_s=end, pipeline=mp, keep_results=False)
    return mp.events


def _inject(tmp_path, spec):
    out = tmp_path / "faulty.tlog"
    rewrite_tlog(ALFA, out, [parse_fault(spec)], seed=1)
    return out


def _first(events, kind, onset):
    for e in events:
        if e.kind == kind and e.state == "detected" and e.t_s - T0 >= onset - 1e-3:
            return e.t_s - T0 - onset, e
    return None, None


@pytest.mark.parametrize("log", [ALFA, SITL_PLANE, SITL_QUADPLANE],
                         ids=["real", "sitl-plane", "sitl-quadplane"])
def test_no_false_alarm_on_healthy_flights(log):
    """The engine failure at 116.3 s of the real flight is not a pitot fault either."""
    events = _events(log, end=None)
    assert [e for e in events if e.kind == "pitot_fault"] == []
    assert [e for e in events if e.kind == "gnss_fault"] == []


def test_abrupt_drop_detected_within_0_2_s(tmp_path):
    """The pitot streams at 10 Hz here, so the 0.12 s derivative persistence is two
    samples: 0.1 s plus the onset's offset to the next sample, plus the log's jitter
    (one sample interval at 90 s is 126 ms)."""
    times = []
    for onset in ONSETS:
        dt, ev = _first(_events(_inject(tmp_path, f"pitot-drop@{onset}")), "pitot_fault", onset)
        assert dt is not None and dt <= 0.22, (onset, dt, ev)
        times.append(dt)
    assert sorted(times)[len(times) // 2] <= 0.2, times


#: every 5 s over the cruise between the quick convergence and the engine failure
RAMP_ONSETS = tuple(float(t) for t in range(25, 110, 5))


def test_ramp_detected_faster_than_the_paper(tmp_path):
    """-2.5 m/s^2 ramp: the paper needs 2.5 s (its Fig. 8b), PX4's and ArduPilot's checks
    5-10 s on this flight (tools/detection_table.py). Ours, mostly by the lift-confirmed
    test (monitors/lift.py): median 1.21 s, 14 of these 17 onsets within the issue's
    1.5 s, the slowest 1.83 s (a gust that moves the pitot up as the ramp starts)."""
    times, crits = [], []
    for onset in RAMP_ONSETS:
        dt, ev = _first(_events(_inject(tmp_path, f"pitot-ramp@{onset}:-2.5")), "pitot_fault",
                        onset)
        assert dt is not None and dt <= 2.2, (onset, dt, ev)
        times.append(dt)
        crits.append(ev.criterion)
    assert sorted(times)[len(times) // 2] <= 1.3, times
    assert sum(t <= 1.5 for t in times) >= 12, times
    assert crits.count("lift") >= len(crits) // 2, crits


@pytest.mark.parametrize("onset", ONSETS[:4])
def test_slow_drift_detected_before_the_error_reaches_4_mps(tmp_path, onset):
    dt, ev = _first(_events(_inject(tmp_path, f"pitot-ramp@{onset}:-0.1")), "pitot_fault",
                    onset)
    assert dt is not None and 0.1 * dt < 4.0, (dt, ev)


@pytest.mark.parametrize("kind", ["gnss-zero", "gnss-frozen"])
@pytest.mark.parametrize("onset", ONSETS[:5])
def test_gnss_fault_is_reported_as_gnss_within_1_s_and_never_as_pitot(tmp_path, kind, onset):
    events = _events(_inject(tmp_path, f"{kind}@{onset}/5"))
    dt, ev = _first(events, "gnss_fault", onset)
    assert dt is not None and dt <= 1.0, (dt, ev)
    assert [e for e in events if e.kind == "pitot_fault"] == []
    cleared = [e for e in events if e.kind == "gnss_fault" and e.state == "cleared"]
    assert cleared and cleared[0].t_s - T0 > onset + 5.0


def test_recovery_is_automatic_after_the_healthy_period(tmp_path):
    events = _events(_inject(tmp_path, "pitot-drop@50/10"))
    det = [e for e in events if e.kind == "pitot_fault" and e.state == "detected"]
    clr = [e for e in events if e.kind == "pitot_fault" and e.state == "cleared"]
    assert len(det) == 1 and len(clr) == 1
    # healthy again at 60 s; cleared after the 5 s sustained healthy period
    assert 65.0 <= clr[0].t_s - T0 <= 68.0
    assert clr[0].detail["was"] == det[0].criterion


def test_frozen_pitot_is_detected(tmp_path):
    dt, ev = _first(_events(_inject(tmp_path, "pitot-frozen@60")), "pitot_fault", 60.0)
    assert dt is not None and dt <= 2.6 and ev.criterion == "stuck"
