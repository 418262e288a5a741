"""GNSS innovation alarms isolated by paper Table 4 (monitors/gnss_isolation.py).

On the simulated ``vsqp-transition`` flight, seed 1, the nominal force model meets the
perturbed truth badly as the wing reaches 90 deg: the hover rotors spin down through
the model's 2500 RPM drag cut-off and the pusher's RPM drops faster than the truth's
lagged thrust, the a_x model innovation jumps and drags the estimate by about 2.6 m/s
in one step, and the next GNSS fixes disagree with the estimate (2.7 m/s against a
sigma of 0.3-0.4 m/s). The GNSS is healthy: the IMU explains its velocity change. The
monitors must not call that a GNSS fault, and must still catch a GNSS that fails at
that very moment or anywhere else, within the issue's 1 s, without blaming the pitot.

The jolt needs the calm vertical wind the profile had when it was found (q_wind_d
1.25e-5, vsqp_model.md): with the shipped 1.0 the vertical wind takes what the GNSS
fixes then say and no alarm is raised, isolated or not. The rule is tested where the
jolt happens (``CALM``); the failing GNSS is caught with the shipped profile.
"""

from __future__ import annotations

import pytest

from synthair_companion.faults import parse_fault, rewrite_tlog
from synthair_companion.monitors.config import MonitorsSection
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile

#: Seconds into the log of the model's jolt on this flight (the step at 75.96 s that
#: used to raise the GNSS alarm at 76.4 s), and a plain forward-flight time.
JOLT_S = 75.9
CRUISE_S = 120.0


@pytest.fixture(scope="module")
def flight(default_flight):
    """vsqp-transition seed 1 at the defaults (conftest: flown once per session)."""
    return default_flight("vsqp-transition", 1)[0]


def _calm(prof):
    """The profile with the calm vertical wind of vsqp_model.md."""
    q = list(prof.noise.q_wind)
    return prof.model_copy(update={"noise": prof.noise.model_copy(
        update={"q_wind": [q[0], q[1], 1.25e-5]})})


def _run(log, cfg: MonitorsSection | None = None, calm: bool = False):
    prof = load_profile("vsqp")
    if calm:
        prof = _calm(prof)
    mp = MonitoredPipeline(prof, cfg=cfg)
    run = process_tlog(log, prof, pipeline=mp, parallel=False)
    events = [(e.t_s - run.log_start_rx_s, e.kind, e.criterion)
              for e in mp.events if e.state == "detected"]
    return mp, events


def test_a_model_jolt_is_not_blamed_on_the_gnss(flight):
    mp, events = _run(flight, calm=True)
    assert [e for e in events if e[1] == "gnss_fault"] == []
    assert mp.gnss_alarms_withheld >= 1
    assert [e for e in events if e[1] == "pitot_fault"] == []


def test_without_the_isolation_the_jolt_raises_a_gnss_alarm(flight):
    """The flight above does exercise the rule: switched off, the alarm is back."""
    cfg = MonitorsSection()
    cfg = cfg.model_copy(update={"gnss": cfg.gnss.model_copy(update={"imu_isolation": False})})
    mp, events = _run(flight, cfg, calm=True)
    gnss = [e for e in events if e[1] == "gnss_fault"]
    assert gnss and JOLT_S < gnss[0][0] < JOLT_S + 1.5, events
    assert mp.gnss_alarms_withheld == 0


def test_with_the_shipped_vertical_wind_there_is_no_jolt_to_withhold(flight):
    """The same flight with the shipped profile: no GNSS alarm even without the rule."""
    cfg = MonitorsSection()
    cfg = cfg.model_copy(update={"gnss": cfg.gnss.model_copy(update={"imu_isolation": False})})
    _, events = _run(flight, cfg)
    assert [e for e in events if e[1] in ("gnss_fault", "pitot_fault")] == []


@pytest.mark.parametrize("kind", ["gnss-zero", "gnss-frozen"])
@pytest.mark.parametrize("onset", [JOLT_S, CRUISE_S])
def test_a_failing_gnss_is_still_caught_during_a_jolt_and_in_cruise(flight, tmp_path,
                                                                      kind, onset):
    out = tmp_path / "f.tlog"
    rewrite_tlog(flight, out, [parse_fault(f"{kind}@{onset}/5")])
    _, events = _run(out)
    gnss = [e for e in events if e[1] == "gnss_fault" and e[0] >= onset - 1e-3]
    assert gnss, events
    assert gnss[0][0] - onset <= 1.0, gnss
    assert [e for e in events if e[1] == "pitot_fault"] == []


def test_gnss_lost_for_5_s_is_an_event_until_it_is_back_and_healthy(flight, tmp_path):
    """No velocity message for 5 s in cruise (the IMU still arriving): a gnss_fault
    ``lost`` after loss_s of steps, cleared once the fixes have been consistent for
    recovery_s after they return; the pitot is not judged meanwhile, nor blamed."""
    from synthair_companion.faults import parse_fault, rewrite_tlog

    lost = tmp_path / "lost.tlog"
    rewrite_tlog(flight, lost, [parse_fault(f"gnss-loss@{CRUISE_S}:5")])
    prof = load_profile("vsqp")
    mp = MonitoredPipeline(prof)
    run = process_tlog(lost, prof, pipeline=mp, parallel=False)
    gnss = [(e.t_s - run.log_start_rx_s, e.state, e.criterion)
            for e in mp.events if e.kind == "gnss_fault"]
    cfg = MonitorsSection().gnss
    [(t_lost, _, _), (t_back, state, why)] = gnss
    assert CRUISE_S + cfg.loss_s - 0.05 <= t_lost <= CRUISE_S + cfg.loss_s + 0.3, gnss
    assert (state, why) == ("cleared", "recovered")
    assert CRUISE_S + 5.0 + cfg.recovery_s <= t_back <= CRUISE_S + 5.0 + cfg.recovery_s + 1.0
    assert not [e for e in mp.events if e.kind == "pitot_fault"]
    # the healthy flight has no such event
    mp0, events0 = _run(flight)
    assert not [e for e in events0 if e[2] == "lost"]
