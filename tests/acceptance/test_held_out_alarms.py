"""Healthy flights from the false-alarm count's held-out seeds (41-48) that raised a
failed-stage alarm, each cut to the minutes where it did (issue 17, "budgets, counted":
docs/fault-detection.md, "The 40 h count"). Each test shows the situation is still
there, so the rule, not a changed flight, is what removed the alarm."""

from __future__ import annotations

import pytest

from synthair_companion.monitors import pitot as P
from synthair_companion.monitors.config import MonitorsSection
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from synthair_companion.sim import SimConfig, simulate_to_files


def _fly(tmp_path, scenario: str, seed: int, duration_s: float, profile: str,
         cfg: MonitorsSection | None = None):
    tlog = tmp_path / f"{scenario}-{seed}.tlog"
    if not tlog.exists():
        simulate_to_files(SimConfig(scenario, seed=seed, duration_s=duration_s,
                                    turbulence="moderate"), tlog)
    prof = load_profile(profile)
    mp = MonitoredPipeline(prof, cfg=cfg)
    trace = []
    sample = mp.pitot.sample

    def traced(t_s, pitot_tas, syn, rx_s=None):
        ev = sample(t_s, pitot_tas, syn, rx_s)
        if syn is not None:
            trace.append((t_s, mp.pitot.suspended_reason, mp.pitot.res.value,
                          syn.hover_rpm, syn.hover_blind))
        return ev

    mp.pitot.sample = traced
    process_tlog(tlog, prof, pipeline=mp, keep_results=False)
    return [e for e in mp.events if e.state == "detected"], trace


def test_a_kinematic_estimate_that_wanders_in_a_gust_is_not_high(tmp_path):
    """fixedwing-loiter, moderate turbulence, seed 48: 50 s after takeoff the kinematic
    estimate is 7 m/s above the healthy pitot (the wind it learnt over the first turn
    changed by 6 m/s), with a sigma of 0.2 m/s. ``high`` fired at 51 s; the pitot had not
    moved, the estimate had, and ``high`` now asks which one moved."""
    events, trace = _fly(tmp_path, "fixedwing-loiter", 48, 120.0, "fixedwing")
    assert [e for e in events if e.kind == "pitot_fault" and e.stage == "failed"] == []
    judged = [abs(rf) for _, reason, rf, _, _ in trace if reason is None]
    assert max(judged) > 6.0  # beyond z_high (5.5 m/s): the case is still there


def test_the_x_axis_is_not_judged_while_the_filter_starts(tmp_path):
    """vsqp-transition, moderate turbulence, seed 42: the filter starts in the takeoff
    hover with an a_x innovation of -2.3 m/s^2, which the 0.1 Hz low-pass held above
    the 1.25 threshold for 2 s: ``accel_x_innovation_high`` at 8.6 s on a healthy accelerometer.
    The x axis is judged from min_filter_time_s after the start, as the GNSS is."""
    events, _ = _fly(tmp_path, "vsqp-transition", 42, 60.0, "vsqp")
    assert [e for e in events if e.kind != "pitot_fault"] == []
    at_once, _ = _fly(tmp_path, "vsqp-transition", 42, 60.0, "vsqp",
                      MonitorsSection(min_filter_time_s=0.0))
    assert [e.criterion for e in at_once if e.kind == "accel_fault"] == [
        "accel_x_innovation_high"]


@pytest.mark.parametrize("profile, blind", [("quadplane", True), ("vsqp", False)])
def test_no_verdict_while_a_kinematic_estimate_hovers(tmp_path, profile, blind):
    """The kinematic estimator cannot see the air while the hover rotors carry the
    vehicle: the wind it holds is the one it learnt before (a healthy quadplane-mission
    seed 44 raised ``high`` in its last hover, the pitot reading 10 m/s of gusts against
    a held 4.4). Its verdicts are suspended there with their reason; the force model,
    whose hover rotors are in its model, keeps judging."""
    scenario = "quadplane-mission" if profile == "quadplane" else "vsqp-transition"
    _, trace = _fly(tmp_path, scenario, 1, 120.0, profile)
    hovering = [r for r in trace if r[3] is not None and r[3] > 1000.0]
    assert hovering
    assert any(r[4] for r in hovering) is blind
    assert any(r[1] == P.HOVER_BLIND for r in trace) is blind
