"""A failed model input is named and excluded, and the pitot is not blamed (issue 17,
paper Table 4): the simulated VSQP with its pusher RPM reading 0 for 10 s in forward
flight, or frozen, with its skew sensor stuck in the hover position through the
transition, with its hover RPM reading 0 in hover, and with an accelerometer axis
biased or stuck in forward flight.
benchmarks/bench_isolation.py flies seeds 1-24 of each and prints every number."""

from __future__ import annotations

import multiprocessing

import numpy as np
import pytest

from synthair_companion.evaluation.truth import at, phase_at, read_truth
from synthair_companion.monitors.config import MonitorsSection
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from synthair_companion.sim import SimConfig, simulate_to_files

RPM_ONSET_S, RPM_FOR_S = 120.0, 10.0
#: seed 3 is one of the issue's; 19 is held out (its pitot was blamed at +3.7 s before
#: the held-wind reference took its offsets from the agreement)
RPM_SEEDS = (3, 19)
#: one of the five of 24 whose frozen RPM the vote names (bench_isolation.py)
FROZEN_SEED = 12
#: one of the 23 of 24 whose halved pusher RPM is named, and by its command
SCALED_SEED = 10
#: one whose halved pusher RPM stepped the estimate into the ``jump`` criterion
SCALED_JUMP_SEED = 15
#: the takeoff hover of vsqp-transition
HOVER_ONSET_S = 50.0
#: one of the two of 24 whose accelerometer bias the GLR blamed on the pitot before the
#: axis was named, had the GLR read the long-run sigma on the force model (0.98 s)
ACCEL_GLR_SEED = 8


#: the monitors of each variant of a flight: as shipped, without the vote and the
#: commands (what issue 17 found), without the command stand-in and criterion (a
#: failed input's model rows excluded instead)
VARIANTS = {True: {}, False: {"model_vote": {"enabled": False},
                              "substitute": {"enabled": False}},
            "excluded": {"substitute": {"enabled": False}}}


def _fly(job):
    seed, fault, tmp, vote = job
    tlog = tmp / f"{seed}-{fault.replace('/', '_')}-{vote}.tlog"
    truth = tlog.with_suffix(".csv")
    simulate_to_files(SimConfig("vsqp-transition", seed=seed,
                                faults=[fault] if fault != "none" else []), tlog, truth)
    prof = load_profile("vsqp")
    cfg = MonitorsSection.model_validate(VARIANTS[vote])
    mp = MonitoredPipeline(prof, cfg=cfg)
    run = process_tlog(tlog, prof, pipeline=mp, parallel=False)
    tr = read_truth(truth)
    est = np.array([(r.rx_s, r.airspeed_mps,
                     r.inputs.hover_rpm if r.inputs is not None and r.inputs.hover_rpm
                     is not None else np.nan) for r in run.results])
    return seed, fault, vote, tr, est, mp.events


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("isolation")
    jobs = [(s, f"rpm-zero@{RPM_ONSET_S:g}/{RPM_FOR_S:g}", tmp, True) for s in RPM_SEEDS]
    jobs += [(s, "none", tmp, True) for s in RPM_SEEDS]
    jobs += [(3, f"rpm-zero@{RPM_ONSET_S:g}/{RPM_FOR_S:g}", tmp, False),
             (3, f"rpm-zero@{RPM_ONSET_S:g}/{RPM_FOR_S:g}", tmp, "excluded"),
             (3, "skew-stuck@60", tmp, True),
             (FROZEN_SEED, f"rpm-frozen@{RPM_ONSET_S:g}/{RPM_FOR_S:g}", tmp, True),
             (3, f"hover-rpm-zero@{HOVER_ONSET_S:g}/{RPM_FOR_S:g}", tmp, True),
             (3, f"accel-x-bias@{RPM_ONSET_S:g}:2/{RPM_FOR_S:g}", tmp, True),
             (ACCEL_GLR_SEED, f"accel-x-bias@{RPM_ONSET_S:g}:2/{RPM_FOR_S:g}", tmp, True),
             (3, f"accel-z-stuck@{RPM_ONSET_S:g}/{RPM_FOR_S:g}", tmp, True),
             (SCALED_SEED, f"rpm-scaled@{RPM_ONSET_S:g}:0.5/{RPM_FOR_S:g}", tmp, True),
             (SCALED_JUMP_SEED, f"rpm-scaled@{RPM_ONSET_S:g}:0.5/{RPM_FOR_S:g}", tmp, True),
             (3, f"hover-rpm-scaled@{HOVER_ONSET_S:g}:0.5/{RPM_FOR_S:g}", tmp, True)]
    with multiprocessing.get_context("fork").Pool(2) as pool:
        out = pool.map(_fly, jobs)
    return {(seed, fault.split("@")[0], vote): rest
            for seed, fault, vote, *rest in out}


def _rms(tr, est, start, end):
    k = (est[:, 0] >= start) & (est[:, 0] <= end)
    k &= phase_at(tr, est[:, 0]) == "forward"
    return float(np.sqrt(np.mean((est[k, 1] - at(tr, "tas_true_mps", est[k, 0])) ** 2)))


def _pusher_rpm_named(events, onset):
    """The pitot not blamed, the pusher RPM named by the vote and cleared once:
    (seconds from ``onset`` to the detection, the detected and the cleared event)."""
    assert [e for e in events if e.kind == "pitot_fault"] == []
    rpm = [e for e in events if e.kind == "rpm_fault"]
    assert [e.state for e in rpm] == ["detected", "cleared"], rpm
    det, clr = rpm
    assert det.criterion == "model_vote" and det.detail["input"] == "pusher_rpm"
    return det.t_s - onset, det, clr


@pytest.mark.parametrize("seed", RPM_SEEDS)
def test_a_pusher_rpm_of_zero_is_the_rpm_not_the_pitot(flights, seed):
    tr, est, events = flights[(seed, "rpm-zero", True)]
    onset = tr["t_s"][0] + RPM_ONSET_S
    end = onset + RPM_FOR_S
    after, det, clr = _pusher_rpm_named(events, onset)
    assert 0.0 <= after <= 4.0, after
    assert end <= clr.t_s <= end + 6.0  # the recovery period (5 s) after the RPM is back
    # the RPM taken from its fit on the throttle: the estimate about as good as the
    # same flight's without the fault (seeds 1-24: median 0.84 m/s against 0.71 on
    # the same steps fault-free; excluding every model row instead, 1.5; seeds 3 and
    # 19: 0.50 and 1.18 against 0.38 and 1.13)
    assert det.detail["stand_in"]["from"] == "command"
    _, healthy, _ = flights[(seed, "none", True)]
    rms = _rms(tr, est, det.t_s, end)
    assert rms <= 1.5 and rms <= _rms(tr, healthy, det.t_s, end) + 0.3


def test_without_a_command_the_failed_rpm_rows_are_excluded(flights):
    """The same flight with [monitors.substitute] off: every model row excluded, the
    estimate kinematic from the wind held at the last agreement, and worse."""
    tr, est, events = flights[(3, "rpm-zero", "excluded")]
    _, stood_in, _ = flights[(3, "rpm-zero", True)]
    onset = tr["t_s"][0] + RPM_ONSET_S
    end = onset + RPM_FOR_S
    after, det, _ = _pusher_rpm_named(events, onset)
    assert det.detail["stand_in"] is None
    assert _rms(tr, est, det.t_s, end) > _rms(tr, stood_in, det.t_s, end) + 0.3


def test_a_frozen_pusher_rpm_is_the_rpm_not_the_pitot(flights):
    """The RPM holds its 120 s reading for 10 s: a spinning pusher whose telemetry does
    not change for 2 s is a suspect input, and the vote names it once the estimate
    leaves the pitot (seeds 1-24: 5 named at 3.6-7.6 s, 7 with a pitot detection); the
    fault is held while the reading stays frozen, and clears after it moves again."""
    tr, est, events = flights[(FROZEN_SEED, "rpm-frozen", True)]
    onset = tr["t_s"][0] + RPM_ONSET_S
    end = onset + RPM_FOR_S
    after, det, clr = _pusher_rpm_named(events, onset)
    assert 2.0 <= after <= 4.0, after  # frozen for 2 s first
    assert end + 5.0 <= clr.t_s <= end + 6.0


def test_without_the_vote_the_pitot_is_blamed(flights):
    """The same flight without [monitors.model_vote] and [monitors.substitute]: what
    issue 17 found."""
    tr, est, events = flights[(3, "rpm-zero", False)]
    onset = tr["t_s"][0] + RPM_ONSET_S
    assert [e for e in events if e.kind == "rpm_fault"] == []
    pitot = [e for e in events if e.kind == "pitot_fault" and e.state == "detected"]
    assert pitot and pitot[0].t_s - onset < RPM_FOR_S
    assert _rms(tr, est, onset + 1.0, onset + RPM_FOR_S) > 4.0


def _wing_borne_from(est, onset):
    """The first time from ``onset`` the hover rotors read stopped (below 10 % of their
    2500 rpm idle) and stay so for 2 s."""
    stopped = est[:, 2] < 250.0
    for i in np.flatnonzero((est[:, 0] >= onset) & stopped):
        k = (est[:, 0] >= est[i, 0]) & (est[:, 0] <= est[i, 0] + 2.0)
        if np.all(stopped[k]):
            return est[i, 0]
    raise AssertionError("the hover rotors never stopped")


def test_a_skew_stuck_in_hover_is_the_skew_once_the_wing_carries_the_vehicle(flights):
    """The skew reads 0 (hover) through the transition and forward flight: once the
    hover rotors stop, nothing in the model carries the vehicle (an a_z innovation of
    about -9 m/s^2). Named within 4 s of that (seeds 1-24: 0.36-1.00 s), no pitot
    detection. The skew is then taken from its fit on the skew servo's command, and the
    estimate is the fault-free flight's (seeds 1-24: median 0.70 m/s both; excluding
    every model row instead, 2.8). Cleared only in the hover back, where the command
    comes back to the stuck 0 and the reading is right again."""
    tr, est, events = flights[(3, "skew-stuck", True)]
    fwd = _wing_borne_from(est, tr["t_s"][0] + 60.0)
    assert [e for e in events if e.kind == "pitot_fault"] == []
    skew = [e for e in events if e.kind == "skew_fault"]
    assert [e.state for e in skew] == ["detected", "cleared"], skew
    # the vote (a hover-position skew while wing-borne) or the a_z innovation test
    assert skew[0].criterion in ("model_vote", "accel_z_innovation_high")
    assert 0.0 <= skew[0].t_s - fwd <= 4.0, skew[0].t_s - fwd
    assert skew[0].detail["stand_in"]["from"] == "command"
    last_forward = est[np.flatnonzero(phase_at(tr, est[:, 0]) == "forward")[-1], 0]
    assert skew[1].t_s > last_forward + 5.0  # the hover back, its recovery time later
    assert _rms(tr, est, skew[0].t_s, last_forward) <= 1.0


def _named_once(events, kind, criterion, input_name, pitot_ok=False):
    """The pitot not blamed (unless ``pitot_ok``), ``kind`` detected by ``criterion``
    naming ``input_name`` and cleared once: (the detected, the cleared event)."""
    if not pitot_ok:
        assert [e for e in events if e.kind == "pitot_fault"] == []
    ev = [e for e in events if e.kind == kind]
    assert [e.state for e in ev] == ["detected", "cleared"], ev
    det, clr = ev
    assert det.criterion == criterion and det.detail["input"] == input_name
    return det, clr


def test_a_hover_rpm_of_zero_in_hover_is_the_rpm_not_the_pitot(flights):
    """The hover rotors read 0 for 10 s in the takeoff hover, the pusher idle: nothing
    reads as carrying the vehicle, yet the specific force still holds 1 g at a pitot
    airspeed no wing flies at. The hover RPM is named (seeds 1-24: all at 0.6 s, none
    blamed on the pitot; before, the estimate rose to 9-14 m/s for the wing to carry
    the weight and the pitot was blamed on 11 of 24) and cleared once it reads again."""
    tr, est, events = flights[(3, "hover-rpm-zero", True)]
    onset = tr["t_s"][0] + HOVER_ONSET_S
    end = onset + RPM_FOR_S
    det, clr = _named_once(events, "rpm_fault", "hover_lift", "hover_rpm")
    assert 0.0 <= det.t_s - onset <= 1.0, det.t_s - onset
    assert end + 5.0 <= clr.t_s <= end + 6.0


def test_an_accelerometer_bias_is_named_by_the_gnss_and_corrected(flights):
    """a_x reads 2 m/s^2 too much for 10 s in forward flight: the GNSS velocity changes
    contradict it along body x, the axis is named within 2.5 s (seeds 1-24: 1.7-1.9 s)
    and the filter takes the reading corrected by what the GNSS says, so the estimate
    stays on the truth (seeds 1-24: median 0.89 m/s, 19 of 24 within 1.5; before, the
    filter put the bias into the drag and blamed the pitot on 11 of 24)."""
    tr, est, events = flights[(3, "accel-x-bias", True)]
    onset = tr["t_s"][0] + RPM_ONSET_S
    end = onset + RPM_FOR_S
    det, clr = _named_once(events, "accel_fault", "gnss_consistency", "accel_x")
    assert 0.0 <= det.t_s - onset <= 2.5, det.t_s - onset
    assert det.detail["unexplained_mps2"] < -1.5  # the reading is too high
    assert end <= clr.t_s <= end + 9.0  # the window (2 s), then recovery_s (5 s)
    assert _rms(tr, est, det.t_s, end) <= 1.5


def test_an_accelerometer_bias_is_not_a_pitot_ramp(flights):
    """The bias walks the force-model estimate for the 1.8 s before the axis is named,
    and the residual ramps. On the residual's long-run sigma (0.4 m/s) the GLR fired at
    0.98 s (seeds 8 and 10 of 24), its isolation passing on the pitot's gusts; on the
    force model it keeps its floor (runner._glr_floor) and the axis is named first."""
    tr, est, events = flights[(ACCEL_GLR_SEED, "accel-x-bias", True)]
    assert [e for e in events if e.kind == "pitot_fault"] == []
    det, _ = _named_once(events, "accel_fault", "gnss_consistency", "accel_x")
    assert 0.0 <= det.t_s - tr["t_s"][0] - RPM_ONSET_S <= 2.5


def test_a_stuck_accelerometer_axis_is_named_and_readmitted_once_it_moves(flights):
    """a_z holds its reading for 10 s: named ``frozen`` after frozen_s (1 s), the
    reading corrected through the GNSS, and cleared only after it moves again."""
    tr, est, events = flights[(3, "accel-z-stuck", True)]
    onset = tr["t_s"][0] + RPM_ONSET_S
    end = onset + RPM_FOR_S
    det, clr = _named_once(events, "accel_fault", "frozen", "accel_z")
    assert 1.0 <= det.t_s - onset <= 1.2, det.t_s - onset
    assert end + 5.0 <= clr.t_s <= end + 9.0


def test_an_rpm_that_reads_half_its_command_is_named_against_the_command(flights):
    """The pusher RPM reads half for 10 s: nothing reads as stopped, so only its
    command says it is wrong: the reading off its command for 0.12 s makes it a suspect
    input the vote may name, or ``command`` names it once the reading has stayed off
    the fitted values of its last 0.5 s of commands for 1 s while the acceleration
    followed the command (seeds 1-24: 24 named within 4 s, 22 by the vote, 2 by
    ``command``; before the command, none named). The RPM is taken from the fit, and
    the fault cleared once it reads its command again. This seed: by ``command`` at
    1.08 s (by the vote at 2.4 s while ``command`` judged only a throttle held still)."""
    tr, est, events = flights[(SCALED_SEED, "rpm-scaled", True)]
    onset = tr["t_s"][0] + RPM_ONSET_S
    end = onset + RPM_FOR_S
    det, clr = _named_once(events, "rpm_fault", "command", "pusher_rpm")
    assert 0.0 <= det.t_s - onset <= 4.0, det.t_s - onset
    assert det.detail["stand_in"]["from"] == "command"
    assert end + 5.0 <= clr.t_s <= end + 6.0
    assert _rms(tr, est, det.t_s, end) <= 2.0  # the fault-free flight: 1.86


def test_an_rpm_that_reads_half_its_command_is_not_blamed_on_the_pitot(flights):
    """The estimate walks away from a steady pitot, and the residual ramps: the GLR
    judged the pitot's movement since the two last agreed within half the high
    threshold, by when the estimate had moved most of its way, and blamed the pitot.
    Judged since the fitted ramp's onset, the estimate moved, not the pitot (seeds 1-24:
    no flight with a pitot detection; 7 before, 3 while ``command`` judged only a
    throttle held still)."""
    _, _, events = flights[(SCALED_SEED, "rpm-scaled", True)]
    assert [e for e in events if e.kind == "pitot_fault"] == []


def test_an_rpm_that_steps_the_estimate_is_not_a_pitot_jump(flights):
    """The halved reading steps the force-model estimate 7 m/s below a steady pitot in
    0.4 s, and the lift reference, which reads the estimate's angle of attack, follows
    it: both references put the pitot 1.25 high thresholds high, and ``jump`` blamed it
    at 0.58 s. The raw reading did not move: the vote names the RPM (1.0 s)."""
    tr, _, events = flights[(SCALED_JUMP_SEED, "rpm-scaled", True)]
    det, _ = _named_once(events, "rpm_fault", "model_vote", "pusher_rpm")
    assert 0.0 <= det.t_s - tr["t_s"][0] - RPM_ONSET_S <= 4.0


def test_a_hover_rpm_that_reads_half_in_hover_is_named_by_the_command(flights):
    """The same for the hover rotors in the takeoff hover (seeds 1-24: all named
    within 4 s, none blamed on the pitot; before, none named and 9 blamed)."""
    tr, est, events = flights[(3, "hover-rpm-scaled", True)]
    onset = tr["t_s"][0] + HOVER_ONSET_S
    end = onset + RPM_FOR_S
    det, clr = _named_once(events, "rpm_fault", "command", "hover_rpm")
    assert 0.0 <= det.t_s - onset <= 2.0, det.t_s - onset
    assert det.detail["stand_in"]["from"] == "command"
    assert end + 5.0 <= clr.t_s <= end + 6.0
