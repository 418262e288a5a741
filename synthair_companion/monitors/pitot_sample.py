"""One pitot sample through every criterion unit (``sample``): the order they run in and
which event wins. ``PitotMonitor.sample`` (pitot.py) calls it and builds the events.

The units, each a module with its own configuration and state array:

* residual.py -- the filtered residual, its rate, their healthy noise, the GLR's and the
  CUSUM's sigma;
* limits.py -- ``high``, ``low``, ``derivative``, ``stuck`` and ``dead``;
* glr.py -- the ramp GLR (window, evaluation, criterion);
* cusum.py -- the CUSUM;
* lift.py -- the lift reference and the ``lift`` criterion;
* drift.py -- the ``drift`` criterion;
* recovery.py -- the latch and its healthy test;
* here: the suspension (why no verdict is possible) and the monitor's clock.

All are plain Python on float arrays (lists where numba cannot run: plain Python
indexes a list twice as fast), compiled together by ``compiled.jit_together`` where
numba runs; tests/acceptance/test_compiled_paths.py holds the two runs equal.
"""

from __future__ import annotations

import numpy as np

from synthair_companion.compiled import jit_together
from synthair_companion.monitors.config import PitotSection
from synthair_companion.monitors.criteria import pmax
from synthair_companion.monitors.cusum import (
    cusum_baseline,
    cusum_config,
    cusum_deviation,
    cusum_has_baseline,
    cusum_hit,
    cusum_quiet,
    cusum_reset,
    cusum_state,
    cusum_statistic,
    cusum_update,
)
from synthair_companion.monitors.drift import C_LIFT_MAX_RMS as DRIFT_LIFT_MAX_RMS
from synthair_companion.monitors.drift import C_MIN_COURSE as DRIFT_MIN_COURSE
from synthair_companion.monitors.drift import (
    DRIFT_FAILED,
    DRIFT_SUSPECT,
    drift_config,
    drift_settled,
    drift_state,
    drift_step,
)
from synthair_companion.monitors.glr import (
    glr_config,
    glr_full,
    glr_hit,
    glr_reset,
    glr_state,
    glr_update,
)
from synthair_companion.monitors.lift import HIT_FAILED as LIFT_FAILED
from synthair_companion.monitors.lift import HIT_SUSPECT as LIFT_SUSPECT
from synthair_companion.monitors.lift import S_BAD_CUTOFF as LIFT_BAD_CUTOFF
from synthair_companion.monitors.lift import (
    lift_config,
    lift_confirms,
    lift_gap,
    lift_interrupt,
    lift_offered,
    lift_quiet,
    lift_state,
    lift_test,
    lift_update,
    lift_vlift,
)
from synthair_companion.monitors.limits import (
    blame_pitot,
    dead_hit,
    derivative_step,
    healthy_rate,
    high_step,
    jump_hit,
    limits_config,
    limits_interrupt,
    limits_state,
    low_step,
    magnitude_thresholds,
    quiet_step,
    stuck_step,
    synthetic_step,
)
from synthair_companion.monitors.recovery import (
    latched,
    latched_suspect,
    recovery_config,
    recovery_state,
    recovery_step,
)
from synthair_companion.monitors.residual import S_BAD_CUTOFF as RESIDUAL_BAD_CUTOFF
from synthair_companion.monitors.residual import (
    cusum_sigma,
    dev_rms,
    deviation_learn,
    glr_sigma,
    noise_known,
    noise_snapshot,
    rate_known,
    rate_rms,
    residual_config,
    residual_learn,
    residual_rate,
    residual_state,
    residual_update,
)

# ---------------------------------------------------------------- results
#: suspension reasons (``code & REASON_MASK``); SIGMA_HIGH is formatted with the sigma
(NO_REASON, NO_ESTIMATE, NOT_JUDGEABLE, SIGMA_HIGH, TOO_SLOW, FLOW_ANGLE, ON_GROUND,
 HOVER_BLIND) = range(8)
REASON_MASK = 7
#: ``code & FAILED_BIT``: the event is at the failed stage (else a suspect)
FAILED_BIT = 8
#: ``code >> EVENT_SHIFT``: the criterion that fired, or a latched fault cleared
EVENT_SHIFT = 4
(EV_NONE, EV_DERIVATIVE, EV_HIGH, EV_LIFT, EV_GLR, EV_LOW, EV_CUSUM, EV_STUCK,
 EV_CLEARED, EV_DEAD, EV_DRIFT, EV_JUMP) = range(12)
#: result, the state untouched, when the GLR window array has no free column: the
#: caller makes room (``glr.make_room``) and calls again
NEED_ROOM = -2

#: the units in the order of ``sample``'s ``states`` and ``configs``
UNITS = ("monitor", "residual", "limits", "glr", "cusum", "lift", "drift", "recovery")

# ---------------------------------------------------------------- the monitor's own
S_PREV_T, S_HAVE_PREV_T = 0, 1  # the previous pitot sample's time [s]
N_STATE = 2
STATE = {"prev_t": S_PREV_T, "have_prev_t": S_HAVE_PREV_T}
C_MAX_SIGMA, C_MIN_AIRSPEED, C_MAX_FLOW_ANGLE = range(3)
N_CONFIG = 3
CONFIG = {"max_sigma": C_MAX_SIGMA, "min_airspeed": C_MIN_AIRSPEED,
          "max_flow_angle": C_MAX_FLOW_ANGLE}


def monitor_config(cfg: PitotSection) -> np.ndarray:
    """The suspension's configuration: ``max_sigma_mps``, ``min_airspeed_mps``,
    ``max_flow_angle_deg``."""
    return np.array([cfg.max_sigma_mps, cfg.min_airspeed_mps, cfg.max_flow_angle_deg])


def pitot_arrays(cfg: PitotSection) -> tuple[tuple, tuple]:
    """Fresh states and the configurations of every unit, in the order of UNITS."""
    states = (np.zeros(N_STATE), residual_state(), limits_state(), glr_state(),
              cusum_state(), lift_state(), drift_state(), recovery_state())
    configs = (monitor_config(cfg), residual_config(cfg), limits_config(cfg),
               glr_config(cfg.glr), cusum_config(cfg.cusum),
               lift_config(cfg.lift, cfg.low.threshold), drift_config(cfg.drift),
               recovery_config(cfg))
    return states, configs


def suspension(c, pitot, airspeed, sigma, alpha_deg, beta_deg, judgeable, near_ground,
               blind):
    """Why no verdict is possible, as a reason code (NO_REASON: verdicts possible): the
    vehicle on or near the ground (the ground reaction is in the accelerometer, and the
    pitot reads the wind over a vehicle at rest), hovering with an estimate blind to the
    air there (``blind``: the kinematic estimator while the hover rotors turn), the
    estimate not judgeable, its sigma too high, too slow for a pitot, flow angles
    outside the pitot's range (+-25 deg: paper Section VI.A)."""
    if near_ground:
        return ON_GROUND
    if blind:
        return HOVER_BLIND
    if not judgeable:
        return NOT_JUDGEABLE
    if sigma > c[C_MAX_SIGMA]:
        return SIGMA_HIGH
    if pmax(pitot, airspeed) < c[C_MIN_AIRSPEED]:
        return TOO_SLOW
    if abs(alpha_deg) > c[C_MAX_FLOW_ANGLE] or abs(beta_deg) > c[C_MAX_FLOW_ANGLE]:
        return FLOW_ANGLE
    return NO_REASON


def sample(states, configs, buf, t_s, pitot, have_syn, airspeed, sigma, sigma_f,
           alpha_deg, beta_deg, converging, judgeable, fz, have_fz, hover, have_hover,
           course_deg, near_ground, blind, floor):
    """One pitot sample (the flags 0.0/1.0): ``(event << EVENT_SHIFT) | stage |
    reason`` (stage: FAILED_BIT or 0, a suspect), or NEED_ROOM. The order:

    1. ``stuck`` on the raw reading; no synthetic estimate: NO_ESTIMATE.
    2. The residual r = pitot - synthetic filtered; the suspension reason.
    3. The GLR window takes r, normalised by glr_sigma (its baseline frozen while
       suspended or latched); the CUSUM the samples with a verdict or a latched fault,
       normalised by cusum_sigma (its baseline frozen while latched).
    4. Suspended (and nothing latched): the lift reference runs without learning, the
       other criteria restart (``drift`` bridges a gap under a second, the CUSUM one
       whose only reason is the estimate's sigma), the residual's noise learns; return
       the reason.
    5. The criteria: high, derivative, low, glr, cusum, lift, dead and jump (after
       lift: they read this sample's lift reference), drift.
    6. Healthy (nothing latched, no abrupt criterion fired): the noise learns.
    7. Latched: the recovery test, EV_CLEARED once healthy for recovery_s.
    8. Nothing latched, or a suspect: the first criterion that fired wins, in the order
       dead, jump, derivative, high, lift (its failed level, or its suspect level with the
       residual beyond the high threshold on the same sample), glr, drift (its failed
       level), low, stuck (the failed stage, FAILED_BIT set: the fastest and most
       specific first); then, with nothing latched, lift and drift (their suspect
       levels) and cusum (the suspect stage: the tests whose healthy alarms are counted
       in hours, docs/fault-detection.md).
    """
    ms, rs, ks, gs, cs, ls, ds, vs = states
    mc, rc, kc, gc, cc, lc, dc, vc = configs
    if glr_full(gs, buf):  # numba does not check bounds: never write past it
        return NEED_ROOM
    have_syn, converging = have_syn != 0.0, converging != 0.0
    have_fz, have_hover = have_fz != 0.0, have_hover != 0.0
    stuck = stuck_step(ks, kc, t_s, pitot, have_syn, airspeed)
    if not have_syn:
        return NO_ESTIMATE
    synthetic_step(ks, airspeed)
    r = pitot - airspeed
    rf = residual_update(rs, rc, t_s, r)
    drf = residual_rate(rs)
    reason = suspension(mc, pitot, airspeed, sigma, alpha_deg, beta_deg, judgeable != 0.0,
                        near_ground != 0.0, blind != 0.0)
    faulty = latched(vs)
    judged = reason == NO_REASON
    # the failed stage's criteria (magnitudes, GLR) read sigma_f: the estimate's sigma
    # with what it leaves unmodelled considered (runner.MonitoredPipeline._reference_sigma);
    # the suspension and the suspect stage's CUSUM read the estimate's own
    noise_snapshot(rs, rc, t_s)
    s_total = cusum_sigma(rs, rc, t_s, sigma)
    glr_update(gs, gc, buf, t_s, rf, airspeed,
               glr_sigma(rs, rc, sigma_f, floor != 0.0), not judged or faulty)
    stat = (cusum_update(cs, cc, t_s, r, s_total, sigma, judged and not faulty)
            if judged or faulty else cusum_statistic(cs))
    dt = t_s - ms[S_PREV_T] if ms[S_HAVE_PREV_T] != 0.0 else 0.0
    ms[S_PREV_T], ms[S_HAVE_PREV_T] = t_s, 1.0
    if not judged and not faulty:
        lift_update(ls, lc, t_s, pitot, fz, have_fz, hover, have_hover, alpha_deg, False)
        lift_interrupt(ls)
        limits_interrupt(ks, False)
        glr_reset(gs)
        # the estimate's sigma alone, past its limit for a sample between two GNSS
        # fixes: a gap the CUSUM bridges (cusum_update); any other reason restarts it
        if reason != SIGMA_HIGH:
            cusum_reset(cs)
        drift_step(ds, dc, t_s, rf, False, False, False, 0.0, sigma_f)
        if airspeed >= mc[C_MIN_AIRSPEED]:
            residual_learn(rs, rc, dt)
        return reason
    rms, known = dev_rms(rs, rc), noise_known(rs, rc)
    z_high, z_low = magnitude_thresholds(ks, kc, sigma_f, rms)
    quiet_step(ks, rf, z_high, airspeed)
    hit_high = high_step(ks, kc, t_s, rf, z_high, airspeed)
    hit_der, z_der = derivative_step(ks, kc, t_s, drf, rate_rms(rs), rate_known(rs, rc),
                                     pitot, airspeed)
    hit_low = low_step(ks, kc, t_s, rf, z_low, converging, airspeed)
    hit_glr = (glr_hit(gs, gc, rf, airspeed, converging)
               and blame_pitot(ks, rf, airspeed))
    hit_cusum = cusum_hit(cs, cc, stat, converging, known)
    hit_lift = lift_test(ls, lc, t_s, pitot, rf, faulty, known, converging, fz, have_fz,
                         hover, have_hover, alpha_deg)
    hit_dead = dead_hit(kc, pitot, airspeed, lift_offered(ls), lift_vlift(ls), z_high)
    hit_jump = jump_hit(ks, kc, pitot, airspeed, lift_offered(ls), lift_vlift(ls), z_high)
    lift_ok = lift_quiet(ls, lc, dc[DRIFT_LIFT_MAX_RMS])
    hit_drift = drift_step(ds, dc, t_s, rf, judged and course_deg >= dc[DRIFT_MIN_COURSE],
                           not faulty, lift_ok, lift_gap(ls) if lift_ok else 0.0, sigma_f)
    if not faulty and not hit_der and not hit_high and not hit_dead and not hit_jump:
        residual_learn(rs, rc, dt)
        if cusum_has_baseline(cs) and 0 < dt and dt < 1.0 and cusum_quiet(cc, stat):
            deviation_learn(rs, rc, cusum_deviation(cs, rf), dt)
    # the lift reference confirming a residual beyond the high threshold on the same
    # sample: two references rule out the gust that high's persistence waits out
    lift_high = lift_confirms(ls) and -rf >= z_high
    fail = (EV_DEAD if hit_dead else EV_JUMP if hit_jump else EV_DERIVATIVE if hit_der
            else EV_HIGH if hit_high
            else EV_LIFT if hit_lift == LIFT_FAILED or lift_high else EV_GLR if hit_glr
            else EV_DRIFT if hit_drift == DRIFT_FAILED else EV_LOW if hit_low else EV_STUCK if stuck
            else EV_NONE)
    if faulty:
        if latched_suspect(vs) and fail != EV_NONE and judged:  # never while suspended
            return (fail << EVENT_SHIFT) | FAILED_BIT | reason
        healthy = recovery_step(vs, vc, t_s, rf, rf - cusum_baseline(cs), dt, rms, known,
                                z_low, z_high, healthy_rate(kc, drf, z_der, rate_rms(rs)),
                                not stuck and judged and drift_settled(ds, dc))
        return (EV_CLEARED << EVENT_SHIFT) | reason if healthy else reason
    if fail != EV_NONE:
        return (fail << EVENT_SHIFT) | FAILED_BIT | reason
    ev = (EV_LIFT if hit_lift == LIFT_SUSPECT else EV_DRIFT if hit_drift == DRIFT_SUSPECT
          else EV_CUSUM if hit_cusum else EV_NONE)
    return (ev << EVENT_SHIFT) | reason


_JIT = jit_together(globals(), ("suspension", "sample"), entries={
    "sample": "UniTuple(float64[::1], 8), UniTuple(float64[::1], 8), float64[:, ::1]"
              + ", float64" * 18})
#: :func:`sample` as Python calls it: compiled, or the plain function
sample_kernel = _JIT.get("sample", sample)


def bad_cutoff(states) -> bool:
    """A low-pass (the residual's or the lift reference's) could not be designed."""
    return bool(states[1][RESIDUAL_BAD_CUTOFF] or states[5][LIFT_BAD_CUTOFF])
