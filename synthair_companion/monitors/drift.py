"""The ``drift`` criterion of the pitot monitor: a slow drift, in either direction.

A pitot that drifts slowly (a leak, water creeping into a port, icing; SITL's
``SIM_ARSPD_RATIO``) moves the residual r = V_pitot - V_synthetic away from the level
it had before, and keeps it there. The test compares the residual's slow level now with
that level ``delay_s`` ago, in units of the residual's own healthy wander then:

    y   = low-pass_tau(r)                     tau = lowpass_s (gusts averaged out)
    b   = running mean of r, then EMA over baseline_tau_s (the estimator's own bias)
    s^2 = mean of (y - b)^2 over noise_tau_s  (how far y wanders on this flight)
    e   = y(t) - b(t - D)                     D = delay_s
    z   = max(k_sigma max(s(t - D), noise_floor_mps), sigma_gain low-pass_tau(sigma_f))
    fire when |e| >= max(min(g z, noise_ceiling min_error_mps), min_error_mps)
         for time_s

sigma_f is the failed stage's sigma of the estimate (the kinematic estimator's gusts
considered, runner.MonitoredPipeline._reference_sigma), low-passed as y is: the wander
s is learnt on the flight's first minutes, which may be calmer than the turbulence now,
and y averages over tau what the estimate's sigma says of one sample (between two GNSS
fixes on a SITL plane it rises from 0.7 to 1.4 m/s and falls back at the next: read
sample by sample it broke the hold every few seconds). Two stages, each
with its own hold: ``suspect`` with g = 1, ``failed`` with g = ``failed_gain``. On a
straight leg a kinematic estimate cannot see the wind change along the track (Borup et
al. Section V), and in light Dryden turbulence it stays beyond z (both its terms) off a
healthy pitot for seconds; a warning may say so, the action waits for a deviation the
estimate's own error does not reach.

Both b and s are read as they were D seconds ago. That is the point: the CUSUM and the
``low`` criterion learn their noise from the very samples they judge, so a drift that
grows over tens of seconds is learnt as noise and raises its own threshold (the SITL
plane: 0.8 -> 2.0 m/s while the pitot drifted 9 m/s low). Here a drift is judged
against a reference it has not yet had time to teach.

Two references where there are two (paper Table 4's isolation: a failed sensor
disturbs its own signal): where the lift reference (lift.py) is fitted and its healthy
gap RMS is at most ``lift_max_rms_mps``, the lift-implied airspeed must see the pitot
move the same way by at least ``lift_agreement`` of e. A gust that the GNSS/inertia
estimate cannot follow moves the residual but not the gap (the wing feels the gust as
the pitot does): moderate Dryden turbulence put the kinematic estimate 4-5 m/s off a
healthy pitot for 20 s (fixedwing-loiter), and the gap did not follow.

The judge starts only where the reference can be right: the filter's ground course has
swept ``min_course_change_deg`` (the wind seen from every side; Borup et al. Section V),
and the wander has been learnt for ``warmup_s`` more. Before that the kinematic wind
estimate is still converging: on a SITL plane with 8 m/s of crosswind the residual moved
2.4 m/s between the first and the fourth leg of a healthy circuit.

One implementation: ``drift_step`` is plain Python on two float arrays (the state and
the configuration below), compiled with the other pitot units
(pitot_sample.py); the monitor without numba calls it as it is.
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.compiled import jit_together
from synthair_companion.monitors.config import DriftSection
from synthair_companion.monitors.criteria import ring_newest, ring_slot

# ---------------------------------------------------------------- state layout
S_Y = 0  # low-pass of the residual [m/s]
S_PREV_T = 1
S_HAVE_PREV_T = 2
S_B = 3  # baseline of the residual [m/s]
S_NB = 4  # time the baseline has learnt [s]
S_MS = 5  # mean square of y - b [m^2/s^2]
S_NN = 6  # time the mean square has learnt [s]
S_G = 7  # low-pass of the lift gap V_lift - V_pitot [m/s]
S_HAVE_G = 8
S_GB = 9  # baseline of that low-pass [m/s]
S_NG = 10  # time the gap baseline has learnt [s]
S_SINCE = 11  # the criterion has held since [s]
S_HAVE_SINCE = 12
S_NEXT_SNAP = 13  # time of the next snapshot [s]
S_SNAP_I = 14  # the ring slot the next snapshot goes to
# what an event reports (written at every judged sample)
S_E = 15  # y minus the delayed baseline [m/s]
S_THRESHOLD = 16  # [m/s]
S_NOISE = 17  # the delayed wander, floored [m/s]
S_BASE = 18  # the delayed baseline [m/s]
S_GAP_DEV = 19  # the gap's low-pass minus its delayed baseline [m/s] (NaN: no lift)
S_HELD = 20  # [s]
S_LATCHED = 21  # the monitor's latched fault is this criterion's
S_RUN = 22  # time the low-pass has run since it last restarted [s]
# the failed stage: its own hold and threshold
S_SINCE_F = 23
S_HAVE_SINCE_F = 24
S_THRESHOLD_F = 25
S_SIGMA_F = 26  # low-pass of sigma_f, as y's [m/s]
# the ring of snapshots (RING_N slots of RING_W values), one every delay / (RING_N - 2)
S_RING = 27
RING_N = 8
RING_W = 6
R_T, R_B, R_MS, R_GB, R_HAVE_GB, R_NN = range(RING_W)  # R_T first (criteria.ring_slot)
N_STATE = S_RING + RING_N * RING_W

# ---------------------------------------------------------------- configuration layout
C_ENABLED = 0
C_TAU = 1
C_DELAY = 2
C_BASELINE_TAU = 3
C_NOISE_TAU = 4
C_WARMUP = 5
C_K = 6
C_FLOOR = 7
C_MIN_ERROR = 8
C_TIME = 9
C_MIN_COURSE = 10
C_LIFT_MAX_RMS = 11
C_LIFT_AGREEMENT = 12
C_RECOVERY_FRACTION = 13
C_SIGMA_GAIN = 14
C_NOISE_CEILING = 15
C_FAILED_GAIN = 16
N_CONFIG = 17
#: what ``drift_step`` returns
DRIFT_NONE, DRIFT_SUSPECT, DRIFT_FAILED = 0, 1, 2


def drift_config(cfg: DriftSection) -> np.ndarray:
    """The configuration array of ``[monitors.pitot.drift]``."""
    c = np.zeros(N_CONFIG)
    c[C_ENABLED] = 1.0 if cfg.enabled else 0.0
    c[C_TAU] = cfg.lowpass_s
    c[C_DELAY] = cfg.delay_s
    c[C_BASELINE_TAU] = cfg.baseline_tau_s
    c[C_NOISE_TAU] = cfg.noise_tau_s
    c[C_WARMUP] = cfg.warmup_s
    c[C_K] = cfg.k_sigma
    c[C_FLOOR] = cfg.noise_floor_mps
    c[C_MIN_ERROR] = cfg.min_error_mps
    c[C_TIME] = cfg.time_s
    c[C_MIN_COURSE] = cfg.min_course_change_deg
    c[C_LIFT_MAX_RMS] = cfg.lift_max_rms_mps
    c[C_LIFT_AGREEMENT] = cfg.lift_agreement
    c[C_RECOVERY_FRACTION] = cfg.recovery_fraction
    c[C_SIGMA_GAIN] = cfg.sigma_gain
    c[C_NOISE_CEILING] = cfg.noise_ceiling
    c[C_FAILED_GAIN] = cfg.failed_gain
    return c


def drift_state() -> np.ndarray:
    """A fresh state: nothing learnt, every snapshot slot empty (time +inf)."""
    s = np.zeros(N_STATE)
    s[S_NEXT_SNAP] = -math.inf
    s[S_GAP_DEV] = math.nan
    for j in range(RING_N):
        s[S_RING + j * RING_W + R_T] = math.inf
    return s


def drift_threshold(c, noise, sigma_f, gain):
    """max(min(gain max(k_sigma noise, sigma_gain sigma_f), noise_ceiling min_error),
    min_error) [m/s] (the module text)."""
    return max(min(gain * max(c[C_K] * noise, c[C_SIGMA_GAIN] * sigma_f),
                   c[C_NOISE_CEILING] * c[C_MIN_ERROR]), c[C_MIN_ERROR])


def drift_step(s, c, t_s, rf, judged, learn, lift_ok, gap, sigma_f):
    """One pitot sample: DRIFT_FAILED when the failed stage's threshold has held for
    ``time_s``, else DRIFT_SUSPECT when the suspect stage's has, else DRIFT_NONE.

    ``rf``: the filtered residual [m/s]; ``judged``: a verdict is possible (the monitor
    not suspended, the course swept; the caller checks both); ``learn``: no fault latched
    (the baseline and the wander learn only then); ``lift_ok``: the lift reference is
    fitted and quiet enough, ``gap`` its V_lift - V_pitot [m/s]; ``sigma_f``: the
    failed stage's sigma of the estimate [m/s] (pitot_sample.sample), low-passed here."""
    if c[C_ENABLED] == 0.0 or not judged:
        # skipped: a gap of a second or more restarts the low-passes and the holds
        # (below), a shorter one is bridged (a SITL plane's kinematic sigma passes
        # max_sigma_mps for one sample between two GNSS fixes: not a reason to restart
        # a 5 s low-pass and a 3 s hold)
        return DRIFT_NONE
    have_prev = s[S_HAVE_PREV_T] != 0.0
    dt = t_s - s[S_PREV_T] if have_prev else 0.0
    if have_prev and dt <= 0.0:
        # a repeated (or older) time stamp: nothing new to judge, and no restart
        return DRIFT_NONE
    s[S_PREV_T] = t_s
    s[S_HAVE_PREV_T] = 1.0
    if not lift_ok:
        s[S_HAVE_G] = 0.0
    if dt >= 1.0 or not have_prev:
        # the first judged sample, or one after a gap: the low-passes restart here
        s[S_Y] = rf
        s[S_SIGMA_F] = sigma_f
        s[S_RUN] = 0.0
        if s[S_NB] == 0.0:
            s[S_B] = rf
        if lift_ok:
            s[S_G] = gap
            s[S_HAVE_G] = 1.0
            if s[S_NG] == 0.0:
                s[S_GB] = gap
        s[S_HAVE_SINCE] = 0.0
        s[S_HAVE_SINCE_F] = 0.0
        return DRIFT_NONE
    a = min(dt / c[C_TAU], 1.0)
    s[S_Y] += a * (rf - s[S_Y])  # first-order low-pass, time constant tau
    s[S_SIGMA_F] += a * (sigma_f - s[S_SIGMA_F])
    s[S_RUN] += dt
    if lift_ok:
        if s[S_HAVE_G] != 0.0:
            s[S_G] += a * (gap - s[S_G])
        else:
            s[S_G] = gap
            s[S_HAVE_G] = 1.0
            if s[S_NG] == 0.0:
                s[S_GB] = gap
    delay = c[C_DELAY]
    o = ring_slot(s, S_NEXT_SNAP, S_SNAP_I, S_RING, RING_N, RING_W, t_s,
                  delay / (RING_N - 2))
    if o >= 0:
        s[o + R_B] = s[S_B]
        s[o + R_MS] = s[S_MS]
        s[o + R_GB] = s[S_GB]
        s[o + R_HAVE_GB] = 1.0 if s[S_NG] > 0.0 else 0.0
        s[o + R_NN] = s[S_NN]
    # the newest snapshot at least `delay` old
    o = ring_newest(s, S_RING, RING_N, RING_W, t_s - delay)
    hit = False
    hit_f = False
    # judged once the low-pass has run one time constant since its restart (it starts
    # at one noisy sample) and the delayed snapshot had learnt for warmup_s
    if o >= 0 and s[S_RUN] >= c[C_TAU] and s[o + R_NN] >= c[C_WARMUP]:
        noise = max(math.sqrt(s[o + R_MS]), c[C_FLOOR])
        e = s[S_Y] - s[o + R_B]
        threshold = drift_threshold(c, noise, s[S_SIGMA_F], 1.0)
        threshold_f = drift_threshold(c, noise, s[S_SIGMA_F], c[C_FAILED_GAIN])
        hit = abs(e) >= threshold
        hit_f = abs(e) >= threshold_f
        gap_dev = math.nan
        if lift_ok and s[o + R_HAVE_GB] != 0.0:
            gap_dev = s[S_G] - s[o + R_GB]
            # the gap grows when the pitot reads low (e < 0): agreement is -sign(e) gap_dev
            if -math.copysign(1.0, e) * gap_dev < c[C_LIFT_AGREEMENT] * abs(e):
                hit = False
                hit_f = False
        s[S_E] = e
        s[S_THRESHOLD] = threshold
        s[S_THRESHOLD_F] = threshold_f
        s[S_NOISE] = noise
        s[S_BASE] = s[o + R_B]
        s[S_GAP_DEV] = gap_dev
    fired = DRIFT_NONE
    if hit:
        if s[S_HAVE_SINCE] == 0.0:
            s[S_SINCE] = t_s
            s[S_HAVE_SINCE] = 1.0
        s[S_HELD] = t_s - s[S_SINCE]
        if s[S_HELD] >= c[C_TIME]:
            fired = DRIFT_SUSPECT
    else:
        s[S_HAVE_SINCE] = 0.0
    if hit_f:
        if s[S_HAVE_SINCE_F] == 0.0:
            s[S_SINCE_F] = t_s
            s[S_HAVE_SINCE_F] = 1.0
        if t_s - s[S_SINCE_F] >= c[C_TIME]:
            fired = DRIFT_FAILED
            s[S_HELD] = t_s - s[S_SINCE_F]
    else:
        s[S_HAVE_SINCE_F] = 0.0
    if learn:
        s[S_NB] += dt
        s[S_B] += dt / min(s[S_NB], c[C_BASELINE_TAU]) * (rf - s[S_B])
        if lift_ok:
            s[S_NG] += dt
            s[S_GB] += dt / min(s[S_NG], c[C_BASELINE_TAU]) * (s[S_G] - s[S_GB])
        d = s[S_Y] - s[S_B]
        first = s[S_NN] == 0.0
        s[S_NN] += dt
        if first:
            s[S_MS] = d * d
        else:
            s[S_MS] += dt / min(s[S_NN], c[C_NOISE_TAU]) * (d * d - s[S_MS])
    return fired


def drift_settled(s, c):
    """For the monitor's recovery: False while a fault this criterion latched still
    shows, |e| at least ``recovery_fraction`` of the (suspect stage's) threshold. The
    baseline stays where it was before the fault (nothing is learnt while one is
    latched), so a drift that is still growing is not re-admitted; the residual's other
    baselines (the CUSUM's, the recovery test's) have followed it."""
    return s[S_LATCHED] == 0.0 or abs(s[S_E]) < c[C_RECOVERY_FRACTION] * s[S_THRESHOLD]


def drift_detail(s: np.ndarray) -> dict:
    """What a ``drift`` event reports, from the state of the sample that fired."""
    gap_dev = float(s[S_GAP_DEV])
    return {"drift_error_mps": float(s[S_E]), "drift_threshold_mps": float(s[S_THRESHOLD]),
            "drift_failed_threshold_mps": float(s[S_THRESHOLD_F]),
            "drift_noise_mps": float(s[S_NOISE]), "drift_baseline_mps": float(s[S_BASE]),
            "drift_lift_gap_change_mps": None if math.isnan(gap_dev) else gap_dev}


# compiled with pitot_sample
_JIT = jit_together(globals(), ("drift_threshold", "drift_step", "drift_settled"))


def drift_latch(s: np.ndarray) -> float:
    """The monitor latched a fault this criterion fired: how long it had held [s]."""
    s[S_LATCHED] = 1.0
    return float(s[S_HELD])


def drift_release(s: np.ndarray) -> None:
    """A latched fault cleared: the criterion's holds restart, nothing is latched."""
    s[S_HAVE_SINCE] = s[S_HAVE_SINCE_F] = s[S_LATCHED] = 0.0
