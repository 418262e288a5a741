"""Fault monitoring on the real flight with faults injected into the tlog (issue 3)."""

from __future__ import annotations

import pytest
from conftest import ALFA, ALFA_ENGINE_FAILURE_S, DATA, SITL_PLANE, SITL_QUADPLANE

from synthair_companion.faults import parse_fault, rewrite_tlog
from synthair_companion.mavlink.tlog import iter_tlog
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile

ONSETS = (30.0, 45.0, 60.0, 75.0, 90.0, 100.0)
T0 = next(iter_tlog(ALFA)).rx_s  # fault times count from the file's first record


def _events(log, end=ALFA_ENGINE_FAILURE_S + 10, profile="kinematic", cfg=None):
    prof = load_profile(profile)
    mp = MonitoredPipeline(prof, cfg=cfg)
    process_tlog(log, prof, end_s=end, pipeline=mp, keep_results=False)
    return mp.events


def _inject(tmp_path, spec, src=ALFA):
    out = tmp_path / "faulty.tlog"
    rewrite_tlog(src, out, [parse_fault(spec)], seed=1)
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


#: every 5 s over the cruise between the quick convergence and the engine failure
CRUISE_ONSETS = tuple(float(t) for t in range(25, 110, 5))
#: arrival times of the pitot's SCALED_PRESSURE records [s from the first record]
PITOT_RX = tuple(r.rx_s - T0 for r in iter_tlog(ALFA) if r.msg.get_type() == "SCALED_PRESSURE")


def _first_faulty_sample(onset):
    return next(t for t in PITOT_RX if t >= onset) - onset


def _dead(enabled: bool):
    from synthair_companion.monitors.config import MonitorsSection

    d = MonitorsSection().model_dump()
    d["pitot"]["dead"]["enabled"] = enabled
    return MonitorsSection(**d)


def test_abrupt_drop_detected_within_0_2_s_at_its_first_sample(tmp_path):
    """A pitot dropping to 0 in cruise is reported on the first faulty sample, by the
    ``dead`` criterion (the reading near zero while the synthetic airspeed says 16-21
    m/s and the lift-implied one 11-19 m/s): 0.00-0.11 s after the onset over these 17 onsets,
    which is when this 10 Hz pitot's next sample arrives. The paper reports 0.16 s."""
    for onset in CRUISE_ONSETS:
        dt, ev = _first(_events(_inject(tmp_path, f"pitot-drop@{onset}")), "pitot_fault", onset)
        first = _first_faulty_sample(onset)
        assert dt is not None and dt <= 0.2, (onset, dt, ev)
        assert abs(dt - first) < 1e-3 and ev.criterion == "dead", (onset, dt, first, ev)
        d = ev.detail
        assert d["pitot_mps"] == 0.0, ev
        assert min(d["lift_airspeed_mps"], d["synthetic_mps"]) >= d["dead_margin_mps"], ev


@pytest.mark.parametrize("onset", [40.0, 60.0])
def test_without_the_dead_criterion_a_drop_waits_for_a_second_sample(tmp_path, onset):
    """What the dead criterion changes: the other criteria confirm on a second sample
    (the derivative's 0.12 s persistence), 0.20-0.24 s after these two onsets, where
    the first faulty sample arrives 0.095 and 0.1 s after the onset and the next one
    0.11-0.14 s later."""
    log = _inject(tmp_path, f"pitot-drop@{onset}")
    dt_on, ev_on = _first(_events(log, cfg=_dead(True)), "pitot_fault", onset)
    dt_off, ev_off = _first(_events(log, cfg=_dead(False)), "pitot_fault", onset)
    assert ev_on.criterion == "dead" and ev_off.criterion != "dead", (ev_on, ev_off)
    second = next(t for t in PITOT_RX if t > onset + _first_faulty_sample(onset)) - onset
    assert abs(dt_off - second) < 1e-3 and dt_off > 0.19, (dt_off, second, ev_off)
    assert dt_on < dt_off - 0.1, (dt_on, dt_off)


def _jump(gain: float):
    from synthair_companion.monitors.config import MonitorsSection

    d = MonitorsSection().model_dump()
    d["pitot"]["dead"]["jump_gain"] = gain
    return MonitorsSection(**d)


@pytest.mark.parametrize("onset", [40.0, 75.0])
def test_a_pitot_blocked_above_zero_jumps_on_its_first_sample(tmp_path, onset):
    """A pitot stuck at 8 m/s (above ``max_reading_mps``: not ``dead``) from 16-22 m/s:
    both references put it more than 1.25 high thresholds above the reading on the first
    faulty sample, ``jump``. Without it (``jump_gain`` 0) the two-sample criteria take
    0.11-0.24 s (0.24 at 40 s: over the issue's 0.2 s for abrupt faults)."""
    log = _inject(tmp_path, f"pitot-const@{onset}:8")
    dt, ev = _first(_events(log), "pitot_fault", onset)
    assert ev.criterion == "jump" and abs(dt - _first_faulty_sample(onset)) < 1e-3, (dt, ev)
    d = ev.detail
    assert dt <= 0.2 and d["pitot_mps"] == pytest.approx(8.0, abs=0.5), ev
    assert d["jump_margin_mps"] >= 1.25 * 5.5, ev
    assert min(d["lift_airspeed_mps"], d["synthetic_mps"]) - d["pitot_mps"] >= (
        d["jump_margin_mps"]), ev
    dt_off, ev_off = _first(_events(log, cfg=_jump(0.0)), "pitot_fault", onset)
    assert ev_off.criterion not in ("dead", "jump") and dt < dt_off <= 0.3, (dt_off, ev_off)


def test_dead_needs_the_lift_reference(tmp_path):
    """The SITL plane's accelerometer carries 25 m/s^2 of simulated vibration: no lift
    reference (its gap RMS is 5-6 m/s), so a drop there is left to the two-sample
    criteria and still caught."""
    prof = load_profile("fixedwing")
    mp = MonitoredPipeline(prof)
    process_tlog(_inject(tmp_path, "pitot-drop@150/5", SITL_PLANE), prof, pipeline=mp,
                 keep_results=False)
    t0 = next(iter_tlog(SITL_PLANE)).rx_s
    det = [e for e in mp.events if e.kind == "pitot_fault" and e.state == "detected"]
    assert det and det[0].criterion != "dead", det
    assert 0.0 <= det[0].t_s - t0 - 150.0 <= 0.3, det
    assert mp.pitot.lift.gap_rms_mps > mp.cfg.pitot.lift.max_rms_mps


RAMP_ONSETS = CRUISE_ONSETS


def test_ramp_is_suspect_fast_and_failed_within_the_papers_time(tmp_path):
    """-2.5 m/s^2 ramp: the paper needs 2.5 s (its Fig. 8b), PX4's and ArduPilot's checks
    5-10 s on this flight (tools/detection_table.py). Ours: the lift-confirmed test
    (monitors/lift.py) raises a suspect at median 1.23 s, 14 of these 17 onsets within
    the issue's 1.5 s, the slowest 1.91 s (a gust that moves the pitot up as the ramp
    starts); its higher level, or the magnitude criteria, confirm the failure within
    2.5 s at every onset (1.10-2.32 s)."""
    suspect, failed, crits = [], [], []
    for onset in RAMP_ONSETS:
        events = _events(_inject(tmp_path, f"pitot-ramp@{onset}:-2.5"))
        dt, ev = _first(events, "pitot_fault", onset)
        assert dt is not None, onset
        suspect.append(dt)
        crits.append(ev.criterion)
        dt_f, ev_f = _first([e for e in events if e.stage == "failed"], "pitot_fault", onset)
        assert dt_f is not None and dt_f <= 2.5, (onset, dt_f, ev_f)
        failed.append(dt_f)
    assert sorted(suspect)[len(suspect) // 2] <= 1.3, suspect
    assert sum(t <= 1.5 for t in suspect) >= 12, suspect
    assert max(suspect) <= 2.2, suspect
    assert crits.count("lift") >= len(crits) // 2, crits
    print(f"\nramp: suspect {sorted(suspect)}\nfailed {sorted(failed)}")


def test_a_suspect_changes_nothing_until_the_failure_is_confirmed(tmp_path):
    """The stages of design.md: a suspect warns and leaves the fault state (the CSV
    column, PITOT_FLT, the exclusions) at 0; the failure that confirms it sets it; the
    recovery ends the failed stage."""
    prof = load_profile("kinematic")
    mp = MonitoredPipeline(prof)
    seen = []

    def on_result(_res):
        for e in mp.pop_events():
            seen.append((e.stage, e.state, mp.state["pitot_fault"], int(mp.pitot.suspect)))

    process_tlog(_inject(tmp_path, "pitot-ramp@60:-2.5/8"), prof, end_s=ALFA_ENGINE_FAILURE_S,
                 pipeline=mp, on_result=on_result)
    assert seen == [("suspect", "detected", 0, 1), ("failed", "detected", 1, 0),
                    ("failed", "cleared", 0, 0)], seen
    det = [e for e in mp.events if e.state == "detected"]
    assert det[1].detail["suspect_for_s"] == pytest.approx(
        det[1].detail["t_sample_s"] - det[0].detail["t_sample_s"])
    assert [e.to_dict()["stage"] for e in mp.events] == ["suspect", "failed", "failed"]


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


def _pitot_events(src, spec, profile, tmp_path, end=None):
    """(seconds from the log's first record, state) of every pitot fault event."""
    t0 = next(iter_tlog(src)).rx_s
    return [(e.t_s - t0, e.state) for e in _events(_inject(tmp_path, spec, src), end, profile)
            if e.kind == "pitot_fault"]


@pytest.mark.parametrize(("spec", "fault_end"), [("pitot-drop@150/5", 155.0),
                                                 ("pitot-ramp@200:-2.5/10", 210.0)])
def test_a_noisy_healthy_pitot_recovers_after_the_healthy_period(tmp_path, spec, fault_end):
    """The SITL plane's healthy residual passes the low threshold in 5-10 % of its
    samples and its estimator's bias wanders (2.3 m/s within the ramp's 12 s): judged
    sample by sample against a fixed 3 m/s, the 5 s drop stayed latched until 215 s and
    the ramp until the log ended. Judged on the residual's 1 s low-pass, with the
    bounds of PitotSection.recovery_k_sigma, both clear about 6 s after the pitot is
    healthy again."""
    ev = _pitot_events(SITL_PLANE, spec, "fixedwing", tmp_path)
    assert [s for _, s in ev] == ["detected", "cleared"], ev
    assert fault_end + 5.0 <= ev[1][0] <= fault_end + 9.0, ev


def test_a_growing_drift_is_not_recovered_while_it_grows(tmp_path):
    """The lift test catches a -0.1 m/s^2 drift at 1.9 m/s, below the low threshold:
    a recovery bounded by the low threshold alone (a draft of this rule) let the pitot
    flap between failed and healthy, 4 detections before the drift ended. Bounded on
    the fault's side by half the residual at detection or 2 RMS of the healthy residual
    (0.9 m/s here), whichever is larger, it stays latched until the drift stops at
    70 s."""
    ev = _pitot_events(ALFA, "pitot-ramp@30:-0.1/40", "kinematic", tmp_path,
                       end=ALFA_ENGINE_FAILURE_S)
    assert [s for _, s in ev] == ["detected", "cleared"], ev
    assert ev[0][0] < 70.0 and 75.0 <= ev[1][0] <= 78.0, ev


def _first_by_stage(tmp_path, spec, onset, src=SITL_PLANE, profile="kinematic"):
    """Seconds from the onset to the first detection of each stage (None: none)."""
    t0 = next(iter_tlog(src)).rx_s
    first: dict[str, float | None] = {"suspect": None, "failed": None}
    for e in _events(_inject(tmp_path, spec, src), None, profile):
        dt = e.t_s - t0 - onset
        if (e.kind == "pitot_fault" and e.state == "detected" and dt > 0
                and first[e.stage] is None):
            first[e.stage] = dt
    return first


@pytest.mark.parametrize(("src", "profile", "onset"), [
    (SITL_PLANE, "kinematic", 150.0), (SITL_PLANE, "kinematic", 200.0),
    (SITL_PLANE, "kinematic", 220.0), (SITL_PLANE, "kinematic", 270.0),
    (SITL_PLANE, "kinematic", 300.0), (SITL_QUADPLANE, "quadplane", 200.0)],
    ids=["plane-150", "plane-200", "plane-220", "plane-270", "plane-300", "quadplane-200"])
def test_a_ramp_on_a_noisy_sitl_pitot_fails_within_the_papers_2_5_s(tmp_path, src,
                                                                     profile, onset):
    """-2.5 m/s^2 on the SITL logs (the plane's pitot noise 1.4 m/s RMS, no lift test):
    measured 1.42-2.47 s. The GLR read the residual's RMS (1.22 m/s on the plane) as
    its variance per second, which the long-run sigma measures (0.5-0.85): 2.17-2.77 s, and
    2.51 s on the quadplane (residual.glr_sigma). Before that its threshold grew with
    the derivative threshold, i.e. with the same broadband noise: 2.17-3.37 s. At 150 s,
    3 s after the plane's first verdict, the GLR waited for the residual's noise to be
    known (10 s): `high` at 2.82 s; judging on the floor, 2.47 s."""
    first = _first_by_stage(tmp_path, f"pitot-ramp@{onset}:-2.5", onset, src, profile)
    assert first["failed"] is not None and first["failed"] <= 2.5, first


@pytest.mark.parametrize(("onset", "stage", "within_s"), [(270.0, "failed", 45.0),
                                                          (300.0, "suspect", 36.0)])
def test_a_drift_on_the_sitl_plane_is_judged_through_its_sigma_spikes(tmp_path, onset,
                                                                      stage, within_s):
    """-0.1 m/s^2 once ``drift`` judges (from 310 s): between two GNSS fixes the
    kinematic sigma spikes, and a one-sample suspension restarted the criterion while
    each spike raised its threshold and broke its hold (270 s: failed 61.9 s after the
    onset; 300 s: suspect at 41.7). Now 42.9 and 32.4 s (4.3 and 3.2 m/s wrong)."""
    first = _first_by_stage(tmp_path, f"pitot-drift@{onset}:-0.1", onset)
    assert first[stage] is not None and first[stage] <= within_s, first


@pytest.mark.parametrize("onset", [200.0, 270.0])
def test_a_drift_on_the_sitl_plane_is_suspect_before_it_is_4_mps_wrong(tmp_path, onset):
    """-0.1 m/s^2 before ``drift`` judges (from 310 s): the CUSUM's suspect (measured
    31.8 and 34.4 s, 3.2 and 3.4 m/s wrong). Its sigma learnt the drift as noise
    (lr_sigma 0.70 -> 4.8 m/s in 40 s), which kept it quiet: at 270 s no suspect,
    failed by `drift` at 42.9 s. At 200 s a one-sample suspension (the estimate's sigma
    between two GNSS fixes) restarted its baseline as a running mean, which took in half
    of the drift, and the noise read 30 s late counted only once it had learnt a minute
    (from 237 s): suspect at 47.5 s."""
    first = _first_by_stage(tmp_path, f"pitot-drift@{onset:g}:-0.1", onset)
    assert first["suspect"] is not None and 0.1 * first["suspect"] < 4.0, first


@pytest.mark.parametrize(("src", "spec", "profile"), [
    (SITL_PLANE, "pitot-const@80:8", "fixedwing"),
    (SITL_PLANE, "pitot-drift@80:-0.3", "fixedwing"),
    (SITL_QUADPLANE, "pitot-const@120:8", "quadplane"),
], ids=["plane-const", "plane-drift", "quadplane-const"])
def test_a_pitot_wrong_before_the_first_verdict_is_never_readmitted(tmp_path, src, spec,
                                                                   profile):
    """A pitot blocked (or drifting) on the ground, before takeoff, held to the end of
    the flight: the residual's baselines learn the fault's level from the first
    verdict. Judged around them alone the fault "recovered" every 5 s and was detected
    again 0.3 s later (40 detections on the plane, as ArduPilot re-enables a failed
    pitot every 44 s); the filtered residual itself must be healthy too
    (monitors/recovery.py): one detection, never cleared."""
    ev = _pitot_events(src, spec, profile, tmp_path)
    assert [s for _, s in ev] == ["detected"], ev


def test_a_blockage_is_not_readmitted_before_it_ends(tmp_path):
    """A constant 8 m/s for 8 s from 200 s of the SITL plane: it cleared at 205.1 s, while
    the pitot still read 8 m/s, and was detected again at 205.4 s."""
    ev = _pitot_events(SITL_PLANE, "pitot-const@200:8/8", "fixedwing", tmp_path)
    assert ev[0][1] == "detected" and ev[0][0] < 200.5, ev
    assert all(t > 208.0 for t, s in ev if s == "cleared"), ev


def test_frozen_pitot_is_detected(tmp_path):
    dt, ev = _first(_events(_inject(tmp_path, "pitot-frozen@60")), "pitot_fault", 60.0)
    assert dt is not None and dt <= 2.6 and ev.criterion == "stuck"


#: 3440-3560 s of one hour of the simulated VSQP, seed 3 (benchmarks/bench_false_alarms.py
#: found its back-transition at 3515.5 s, where the hover rotors spinning up step the
#: force-model estimate 16.7 -> 18.4 -> 13.0 m/s in 0.4 s on a healthy pitot), stored in
#: tests/data: processed from its start it gives the hour's results from 3440 s to the bit.
VSQP_TAIL = DATA / "vsqp_transition_seed3_3440-3560s.tlog"
VSQP_TAIL_T0_S = 3440.0


def _vsqp_tail(log):
    prof = load_profile("vsqp")
    mp = MonitoredPipeline(prof)
    run = process_tlog(log, prof, pipeline=mp, parallel=False)
    return run, mp.events


def test_a_force_model_step_is_not_blamed_on_the_pitot():
    """The residual's rate passes the derivative threshold (37 against 27 m/s^2), but the
    estimate moved and the pitot did not: not a pitot fault (pitot._der_isolated)."""
    run, events = _vsqp_tail(VSQP_TAIL)
    t0 = run.log_start_rx_s - VSQP_TAIL_T0_S
    near = [r for r in run.results if r.valid and 3515.0 <= r.rx_s - t0 <= 3516.5
            and r.pitot_tas_mps is not None]
    syn = [r.airspeed_mps for r in near]
    pit = [r.pitot_tas_mps for r in near]
    assert max(syn) - min(syn) > 4.0 and max(pit) - min(pit) < 3.5, (syn, pit)
    assert [e for e in events if e.kind == "pitot_fault"] == []


#: 3460-3560 s of one hour of the simulated VSQP in moderate turbulence, seed 121
#: (benchmarks/bench_false_alarms.py): the back transition at 3502 s, where the hover
#: rotors spin up, the estimate steps 15.2 -> 17.6 m/s and the pitot falls to 14.3.
VSQP_121_TAIL = DATA / "vsqp_transition_moderate_seed121_3460-3560s.tlog"


def test_the_glr_keeps_its_noise_floor_through_a_back_transition():
    """The residual ramps 3 m/s in 0.7 s as the hover rotors spin up, with the residual's
    long-run sigma at 0.43 m/s: on that sigma the GLR's statistic reached 27 and blamed
    the healthy pitot at 3502.6 s; on a force-model estimate it keeps the floor and the
    residual's RMS (residual.glr_sigma, runner._glr_floor): measured 3.6."""
    prof = load_profile("vsqp")
    mp = MonitoredPipeline(prof)
    peak = [0.0]
    sample = mp.pitot.sample

    def watched(t_s, pitot_tas, syn, rx_s=None):
        ev = sample(t_s, pitot_tas, syn, rx_s)
        peak[0] = max(peak[0], mp.pitot.glr.last.statistic)
        return ev

    mp.pitot.sample = watched
    process_tlog(VSQP_121_TAIL, prof, pipeline=mp, parallel=False, keep_results=False)
    assert [e for e in mp.events if e.kind == "pitot_fault"] == []
    assert peak[0] < 6.0, peak


def test_a_pitot_drop_in_the_same_back_transition_is_still_caught(tmp_path):
    log = tmp_path / "drop.tlog"
    onset = 3515.6 - VSQP_TAIL_T0_S
    rewrite_tlog(VSQP_TAIL, log, [parse_fault(f"pitot-drop@{onset:.1f}/5")], seed=1)
    run, events = _vsqp_tail(log)
    det = [e for e in events if e.kind == "pitot_fault" and e.state == "detected"]
    assert det and 0.0 <= det[0].t_s - run.log_start_rx_s - onset <= 0.3, det
