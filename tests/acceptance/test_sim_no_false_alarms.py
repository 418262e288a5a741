"""Healthy simulated flights: no pitot or GNSS fault alarm, and the estimate near truth.

Every built-in scenario (``sim.scenarios.SCENARIOS`` without the ``jsbsim-*`` ones) is
flown at its default duration with seeds 1 and 2, nothing injected, and processed by
the monitored pipeline with its vehicle's profile (``vsqp``, ``quadplane``,
``fixedwing``; the last two default to the kinematic estimator). A healthy flight
must raise no ``pitot_fault`` and no ``gnss_fault``. The fixed-wing and quadplane
flights must also keep the synthetic airspeed near the truth ``tas_true_mps`` (the
airspeed in the total wind, turbulence included) over the valid forward-flight steps.

Several cases fail today and are marked ``xfail(strict=True)`` with the measured
reason, so each one turns into a failure (XPASS) the day its cause is fixed and the
marker must go. The simulator's measurement chain is not the cause: the pipeline fed
with the simulator's noiseless truth state (attitude, body rates, specific force,
ground velocity at 50 Hz: no sensor model, no telemetry) behaves the same way. What
fails is the estimator and the monitors in low-frequency (Dryden) turbulence, which
the ArduPilot SITL logs do not have (SITL's turbulence is white noise drawn afresh each
physics step, shared/data/README.md). Fixed so far, each by its own change: the
kinematic excitation counted heading (gusts, hover yaw) instead of the ground course
(core/excitation.py); the zero-sideslip pseudo-measurement trusted to 1 m/s against
lateral gusts of 2 m/s (config/kinematic.toml); the magnitude thresholds did not rise
with a gusty residual (monitors/pitot.py); the GLR threshold sat below healthy values
(monitors/config.py); the force-model filter had no wind state fast enough for
Dryden gusts, so its GNSS innovations carried them (vsqp-skewed seed 1 alarmed low at
161.9 s; the gust states, core/ekf.py); the CUSUM and GLR normalised the residual,
correlated over 5-15 s in Dryden turbulence, as if white, and the residual's RMS was
learnt only while the GLR statistic (normalised by that RMS) was low, which left out
the largest healthy excursions: the noise is now at least the residual's long-run
(autocorrelation-inflated) sigma, learnt while the CUSUM is low (monitors/pitot.py,
``_lr_sigma``; quadplane-mission seeds 1/2 alarmed cusum 165.2/161.6 s, fixedwing-loiter
seed 2 low 114.0 s, glr 152.3 s, cusum 247.0 s); the kinematic estimate lost the
wind at 105-120 s of fixedwing-loiter seed 1 (the synthetic airspeed 20 -> 9 m/s while
the truth and the pitot stayed near 18 m/s, sigma 0.14 m/s), and ``low`` called the
healthy pitot at 116.6 s: the failed stage now considers the gusts the kinematic
filter cannot see (monitors/runner.py ``_reference_sigma``). What remains is that
flight's accuracy (KNOWN_INACCURATE).

The VSQP transition flight, seed 1, raised a GNSS alarm at 76.4 s: the nominal force
model steps the estimate as the wing reaches 90 deg and the hover rotors stop (the
truth's perturbed coefficients and lagged thrust against the nominal model), a GNSS
innovation of 2.6 m/s against a sigma of 0.4 m/s on a healthy GNSS. Paper Table 4
isolation now puts it down to the model (monitors/gnss_isolation.py,
tests/test_gnss_isolation.py).
"""

from __future__ import annotations

import csv
import multiprocessing
import os
from dataclasses import dataclass, field

import numpy as np
import pytest
from conftest import DefaultFlights

from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from synthair_companion.sim import PROFILE_OF, SCENARIOS, build_scenario

SCENARIO_NAMES = tuple(s for s in SCENARIOS if not s.startswith("jsbsim-"))
SEEDS = (1, 2)
#: every fault kind: a healthy flight blames no sensor (the model-input isolations of
#: monitors/runner.py included)
ALARM_KINDS = ("pitot_fault", "gnss_fault", "rpm_fault", "skew_fault", "accel_fault")

#: Forward-flight accuracy bounds [m/s], RMS of the synthetic airspeed against
#: ``tas_true_mps`` over the valid steps of the truth phase "forward". The truth is the
#: airspeed in the total wind, so a synthetic airspeed of the *mean* wind (what a
#: kinematic estimator can know) has the along-flow gust as its floor: measured with
#: the ideal |v_ground - w_mean| (airborne above 10 m/s, seeds 1 and 3), 0.7-1.3 m/s
#: in light turbulence (fixedwing-straight, quadplane-mission) and 1.9-2.2 m/s in
#: moderate turbulence (fixedwing-loiter). The bounds are that floor plus 0.7-0.8 m/s
#: (the shared SITL flights, white-noise turbulence, give 0.26 m/s for the plane and
#: 0.16 m/s for the quadplane). Measured (seeds 1 / 2): fixedwing-loiter 3.3 / 2.2,
#: fixedwing-straight 1.1 / 1.05, quadplane-mission 1.7 / 1.1.
RMS_BOUND_MPS = {"fixedwing-loiter": 3.0, "fixedwing-straight": 2.0,
                 "quadplane-mission": 2.0}

_GUSTS = (
    "kinematic estimator in moderate Dryden turbulence: the along-flow gust stays in "
    "the pitot residual, and the estimate loses the wind for tens of seconds")
#: (scenario, seed) -> why it raises alarms today (measured, see the module docstring).
KNOWN_ALARMS: dict[tuple[str, int], str] = {}
KNOWN_INACCURATE = {
    ("fixedwing-loiter", 1): f"{_GUSTS}: forward RMS 3.3 m/s",
}


@dataclass
class Flight:
    scenario: str
    seed: int
    #: (seconds into the log, kind, criterion) of every detected alarm
    alarms: list[tuple[float, str, str]] = field(default_factory=list)
    forward_rms_mps: float = float("nan")
    forward_steps: int = 0


def _fly(job: tuple[str, int, DefaultFlights]) -> Flight:
    scenario, seed, default_flight = job
    # SimConfig(scenario, seed=seed), flown here unless test_sim_accuracy already did
    tlog, truth = default_flight(scenario, seed)
    profile = load_profile(PROFILE_OF[build_scenario(scenario).vehicle])
    mp = MonitoredPipeline(profile)
    # one process: this may run in a pool worker, which cannot start the offline worker
    run = process_tlog(tlog, profile, pipeline=mp, parallel=False)
    out = Flight(scenario, seed)
    out.alarms = [(round(e.t_s - run.log_start_rx_s, 1), e.kind, e.criterion)
                  for e in mp.events if e.kind in ALARM_KINDS and e.state == "detected"]
    with truth.open() as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t_s"]) for r in rows])
    tas = np.array([float(r["tas_true_mps"]) for r in rows])
    phase = np.array([r["phase"] for r in rows])
    res = [r for r in run.results if r.valid]
    if res:
        rx = np.array([r.rx_s for r in res])
        va = np.array([r.airspeed_mps for r in res])
        fwd = phase[np.clip(np.searchsorted(t, rx), 0, len(t) - 1)] == "forward"
        if fwd.any():
            err = va[fwd] - np.interp(rx[fwd], t, tas)
            out.forward_rms_mps = float(np.sqrt(np.mean(err * err)))
            out.forward_steps = int(fwd.sum())
    return out


@pytest.fixture(scope="module")
def flights(default_flight: DefaultFlights) -> dict[tuple[str, int], Flight]:
    """Every (scenario, seed) flown once, on two processes where fork is available
    (about 30 s on two cores, 60 s on one)."""
    jobs = [(sc, seed, default_flight) for sc in SCENARIO_NAMES for seed in SEEDS]
    procs = min(2, os.cpu_count() or 1)
    if procs > 1 and "fork" in multiprocessing.get_all_start_methods():
        with multiprocessing.get_context("fork").Pool(procs) as pool:
            done = pool.map(_fly, jobs, chunksize=1)
    else:
        done = [_fly(j) for j in jobs]
    return {(f.scenario, f.seed): f for f in done}


def _cases(known: dict[tuple[str, int], str], scenarios) -> list:
    out = []
    for sc in scenarios:
        for seed in SEEDS:
            why = known.get((sc, seed))
            marks = [pytest.mark.xfail(strict=True, reason=why)] if why else []
            out.append(pytest.param(sc, seed, marks=marks, id=f"{sc}-seed{seed}"))
    return out


@pytest.mark.parametrize(("scenario", "seed"), _cases(KNOWN_ALARMS, SCENARIO_NAMES))
def test_healthy_flight_raises_no_pitot_or_gnss_alarm(flights, scenario, seed):
    f = flights[(scenario, seed)]
    assert f.alarms == [], f"{scenario} seed {seed}: {f.alarms}"


@pytest.mark.parametrize(("scenario", "seed"),
                         _cases(KNOWN_INACCURATE, [s for s in SCENARIO_NAMES
                                                   if s in RMS_BOUND_MPS]))
def test_forward_flight_airspeed_is_near_truth(flights, scenario, seed):
    f = flights[(scenario, seed)]
    assert f.forward_steps > 1000, f
    assert f.forward_rms_mps <= RMS_BOUND_MPS[scenario], f


def test_every_fixed_wing_and_quadplane_scenario_has_a_bound():
    kinds = {sc: build_scenario(sc).vehicle for sc in SCENARIO_NAMES}
    assert {sc for sc, v in kinds.items() if v in ("fixedwing", "quadplane")} <= set(
        RMS_BOUND_MPS)
