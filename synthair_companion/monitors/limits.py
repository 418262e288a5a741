"""The pitot monitor's threshold criteria on the filtered residual (paper Section VI.A,
Table 3) and on the raw reading: one unit, one configuration and one state array.

* ``high``: |rf| >= z_high for ``high.time_s``, z_high = max(threshold, sigma_gain
  sigma, high_noise_gain dev_rms) (abrupt faults), and the pitot reading has moved at
  least as far as the synthetic airspeed since the two last agreed;
* ``low``: |rf| >= z_low likewise, not during quick convergence (slow bias), and
  isolated as ``high`` where the two have agreed since the last suspension (as is the
  GLR, ``blame_pitot``);
* ``derivative``: |drf| >= z_der = max(threshold, noise_gain rate_rms) for its time,
  once the rate's RMS is learnt, and the pitot reading has moved at least as far as
  the synthetic airspeed since the condition started (Table 4's isolation: a failed
  sensor disturbs its own signal; a force model wrong for a moment moves the estimate
  and leaves the pitot, docs/fault-detection.md);
* ``stuck``: readings within ``stuck_tolerance_mps`` for ``stuck_time_s`` in flight
  (PX4's check);
* ``dead`` (DeadSection): a reading at most ``max_reading_mps`` that both references,
  the synthetic and the lift-implied airspeed, put at least z_high above it, on one
  sample; ``jump``: any reading both put ``jump_gain`` z_high away, on one sample.

dev_rms: the healthy residual's RMS around its baseline (residual.py): gusts the
estimate cannot follow stay in the residual, and the thresholds rise with them.
Plain Python, compiled with the other pitot units.
"""

from __future__ import annotations

import numpy as np

from synthair_companion.compiled import jit_together
from synthair_companion.monitors.config import PitotSection
from synthair_companion.monitors.criteria import (
    PS_HAVE_SINCE,
    PS_SIZE,
    persist_block,
    pmax,
    pmin,
)

# ---------------------------------------------------------------- state layout
P_STUCK, P_HIGH, P_LOW, P_DER = 0, PS_SIZE, 2 * PS_SIZE, 3 * PS_SIZE  # persistence
(S_LAST, S_HAVE_LAST, S_PREV, S_HAVE_PREV, S_LAST_SYN, S_HAVE_LAST_SYN, S_PREV_SYN,
 S_HAVE_PREV_SYN, S_DER_P0, S_DER_S0, S_Z_HIGH, S_Z_DER, S_QUIET_P, S_QUIET_S,
 S_HAVE_QUIET) = range(4 * PS_SIZE, 4 * PS_SIZE + 15)
# S_LAST, S_LAST_SYN: this sample's reading and synthetic airspeed; S_PREV, S_PREV_SYN:
# the ones before; S_DER_P0, S_DER_S0: both before the derivative's condition started;
# S_Z_HIGH, S_Z_DER: this sample's thresholds (what the events report); S_QUIET_P,
# S_QUIET_S: the filtered reading (rf + synthetic) and the synthetic airspeed at the
# last judged sample with |rf| below half z_high (``high``'s isolation)
N_STATE = S_HAVE_QUIET + 1
STATE = {n[2:].lower(): i for n, i in dict(globals()).items()
         if n[:2] in ("S_", "P_") and isinstance(i, int)}
BLOCKS = {P_STUCK: PS_SIZE, P_HIGH: PS_SIZE, P_LOW: PS_SIZE, P_DER: PS_SIZE}

# ---------------------------------------------------------------- configuration layout
(C_STUCK_TOL, C_STUCK_TIME, C_MIN_AIRSPEED, C_HIGH_ENABLED, C_HIGH_THRESHOLD, C_HIGH_TIME,
 C_LOW_ENABLED, C_LOW_THRESHOLD, C_LOW_TIME, C_DER_ENABLED, C_DER_THRESHOLD, C_DER_TIME,
 C_SIGMA_GAIN, C_HIGH_NOISE_GAIN, C_LOW_NOISE_GAIN, C_NOISE_GAIN, C_DEAD_ENABLED,
 C_DEAD_MAX_READING, C_NOISE_CEILING, C_LOW_NOISE_CEILING, C_JUMP_GAIN) = range(21)
N_CONFIG = 21
CONFIG = {n[2:].lower(): i for n, i in dict(globals()).items()
          if n.startswith("C_") and isinstance(i, int)}


def limits_config(cfg: PitotSection) -> np.ndarray:
    """The configuration array of ``high``, ``low``, ``derivative``, ``dead``, the
    gains and the stuck check of ``[monitors.pitot]``."""
    on = {True: 1.0, False: 0.0}
    c = np.zeros(N_CONFIG)
    c[C_STUCK_TOL] = cfg.stuck_tolerance_mps
    c[C_STUCK_TIME] = cfg.stuck_time_s
    c[C_MIN_AIRSPEED] = cfg.min_airspeed_mps
    c[C_HIGH_ENABLED] = on[cfg.high.enabled]
    c[C_HIGH_THRESHOLD] = cfg.high.threshold
    c[C_HIGH_TIME] = cfg.high.time_s
    c[C_LOW_ENABLED] = on[cfg.low.enabled]
    c[C_LOW_THRESHOLD] = cfg.low.threshold
    c[C_LOW_TIME] = cfg.low.time_s
    c[C_DER_ENABLED] = on[cfg.derivative.enabled]
    c[C_DER_THRESHOLD] = cfg.derivative.threshold
    c[C_DER_TIME] = cfg.derivative.time_s
    c[C_SIGMA_GAIN] = cfg.sigma_gain
    c[C_HIGH_NOISE_GAIN] = cfg.high_noise_gain
    c[C_LOW_NOISE_GAIN] = cfg.low_noise_gain
    c[C_NOISE_GAIN] = cfg.noise_gain
    c[C_NOISE_CEILING] = cfg.noise_ceiling
    c[C_LOW_NOISE_CEILING] = cfg.low_noise_ceiling
    c[C_DEAD_ENABLED] = on[cfg.dead.enabled]
    c[C_DEAD_MAX_READING] = cfg.dead.max_reading_mps
    c[C_JUMP_GAIN] = cfg.dead.jump_gain
    return c


def limits_state() -> np.ndarray:
    """A fresh state: no reading yet, no condition holding."""
    return np.zeros(N_STATE)


def stuck_step(s, c, t_s, pitot, have_syn, airspeed):
    """The ``stuck`` check on a new reading (True: it fired); the reading before it
    moves to S_PREV."""
    stuck = False
    have_prev = s[S_HAVE_LAST] != 0.0
    prev = s[S_LAST]
    s[S_PREV], s[S_HAVE_PREV] = prev, s[S_HAVE_LAST]
    if have_prev:
        same = abs(pitot - prev) <= c[C_STUCK_TOL]
        flying = have_syn and airspeed >= c[C_MIN_AIRSPEED]
        stuck = persist_block(s, P_STUCK, t_s, same and flying, c[C_STUCK_TIME])
    s[S_LAST], s[S_HAVE_LAST] = pitot, 1.0
    return stuck


def synthetic_step(s, airspeed):
    """A new synthetic airspeed: the one before it moves to S_PREV_SYN."""
    s[S_PREV_SYN], s[S_HAVE_PREV_SYN] = s[S_LAST_SYN], s[S_HAVE_LAST_SYN]
    s[S_LAST_SYN], s[S_HAVE_LAST_SYN] = airspeed, 1.0


def magnitude_thresholds(s, c, sigma, dev_rms):
    """(z_high, z_low) [m/s]: the configured thresholds, raised by the estimate's sigma
    and by the flight's healthy residual RMS, the latter to at most noise_ceiling
    (high) and low_noise_ceiling (low) times the configured value (a pitot fault of
    that size is judged in any turbulence)."""
    z_high = pmax(pmax(c[C_HIGH_THRESHOLD], c[C_SIGMA_GAIN] * sigma),
                  pmin(c[C_HIGH_NOISE_GAIN] * dev_rms,
                       c[C_NOISE_CEILING] * c[C_HIGH_THRESHOLD]))
    z_low = pmax(pmax(c[C_LOW_THRESHOLD], c[C_SIGMA_GAIN] * sigma),
                 pmin(c[C_LOW_NOISE_GAIN] * dev_rms,
                      c[C_LOW_NOISE_CEILING] * c[C_LOW_THRESHOLD]))
    s[S_Z_HIGH] = z_high
    return z_high, z_low


def quiet_step(s, rf, z_high, airspeed):
    """Remember the filtered reading (rf + synthetic) and the synthetic airspeed while
    the two agree (|rf| below z_high / 2), for ``pitot_moved``."""
    if abs(rf) < 0.5 * z_high:
        s[S_QUIET_P], s[S_QUIET_S], s[S_HAVE_QUIET] = rf + airspeed, airspeed, 1.0


def pitot_moved(s, rf, airspeed):
    """The magnitude criteria's isolation (paper Table 4's logic, as for ``derivative``:
    a failed sensor disturbs its own signal): since pitot and synthetic airspeed last
    agreed, the filtered reading has moved at least as far as the estimate. A
    kinematic estimate whose held wind is wrong in a gust or a wind shift it cannot see
    moves with the ground speed, away from a steady pitot; a blocked or leaking pitot
    moves away from a steady estimate (and the ground speed does not move with it)."""
    return abs(rf + airspeed - s[S_QUIET_P]) >= abs(airspeed - s[S_QUIET_S])


def blame_pitot(s, rf, airspeed):
    """``pitot_moved``, or nothing to tell by: the two have not agreed since the last
    suspension (a pitot wrong from the start is judged)."""
    return s[S_HAVE_QUIET] == 0.0 or pitot_moved(s, rf, airspeed)


def high_step(s, c, t_s, rf, z_high, airspeed):
    """The ``high`` criterion on this sample, isolated (``pitot_moved``). Where the two
    have not agreed since the last suspension (a pitot wrong from the start) ``high``
    cannot tell which moved, and ``low`` judges."""
    held = c[C_HIGH_ENABLED] != 0.0 and persist_block(s, P_HIGH, t_s, abs(rf) >= z_high,
                                                       c[C_HIGH_TIME])
    return held and s[S_HAVE_QUIET] != 0.0 and pitot_moved(s, rf, airspeed)


def healthy_rate(c, drf, z_der, rate_rms):
    """The residual's rate is healthy for recovery: below the derivative threshold, or
    below the flight's own noise level for it uncapped (the ceiling bounds what noise
    may hide of a fault; it must not keep a healthy noisy pitot out)."""
    return abs(drf) < pmax(z_der, c[C_NOISE_GAIN] * rate_rms)


def derivative_step(s, c, t_s, drf, rate_rms, rate_known, pitot, airspeed):
    """The ``derivative`` criterion on this sample, isolated by the pitot's own
    movement: (fired, z_der [m/s^2])."""
    z_der = pmax(c[C_DER_THRESHOLD],
                 pmin(c[C_NOISE_GAIN] * rate_rms, c[C_NOISE_CEILING] * c[C_DER_THRESHOLD]))
    der = abs(drf) >= z_der and rate_known
    if der and s[P_DER + PS_HAVE_SINCE] == 0.0:  # it starts: the readings before it
        s[S_DER_P0] = s[S_PREV] if s[S_HAVE_PREV] != 0.0 else pitot
        s[S_DER_S0] = s[S_PREV_SYN] if s[S_HAVE_PREV_SYN] != 0.0 else airspeed
    s[S_Z_DER] = z_der
    hit = (c[C_DER_ENABLED] != 0.0 and persist_block(s, P_DER, t_s, der, c[C_DER_TIME])
           and abs(pitot - s[S_DER_P0]) >= abs(airspeed - s[S_DER_S0]))
    return hit, z_der


def low_step(s, c, t_s, rf, z_low, converging, airspeed):
    """The ``low`` criterion on this sample (not while the filter converges quickly),
    isolated (``pitot_moved``) where the two have agreed since the last suspension."""
    return (c[C_LOW_ENABLED] != 0.0 and not converging
            and persist_block(s, P_LOW, t_s, abs(rf) >= z_low, c[C_LOW_TIME])
            and blame_pitot(s, rf, airspeed))


def dead_hit(c, pitot, airspeed, lift_offered, v_lift, z_high):
    """The ``dead`` criterion on this sample: the lift reference offered here (so
    wing-borne flight only), the reading near zero, both references z_high above it."""
    return (c[C_DEAD_ENABLED] != 0.0 and lift_offered and pitot <= c[C_DEAD_MAX_READING]
            and airspeed - pitot >= z_high and v_lift - pitot >= z_high)


def jump_hit(s, c, pitot, airspeed, lift_offered, v_lift, z_high):
    """The ``jump`` criterion on this sample: the lift reference offered (wing-borne
    flight only), both references jump_gain z_high or more from the reading, on the
    same side, and the reading the one that moved (``blame_pitot`` on the raw reading,
    which is what jumps: the lift reference reads the estimate's angle of attack, so a
    model input that steps the force-model estimate moves both references away from a
    steady pitot)."""
    z = c[C_JUMP_GAIN] * z_high
    return (c[C_DEAD_ENABLED] != 0.0 and c[C_JUMP_GAIN] > 0.0 and lift_offered
            and blame_pitot(s, pitot - airspeed, airspeed)
            and ((airspeed - pitot >= z and v_lift - pitot >= z)
                 or (pitot - airspeed >= z and pitot - v_lift >= z)))


def limits_interrupt(s, stuck_too):
    """The magnitude and derivative conditions no longer hold (suspended, or a fault
    cleared: then ``stuck`` too)."""
    s[P_HIGH + PS_HAVE_SINCE] = 0.0
    s[P_LOW + PS_HAVE_SINCE] = 0.0
    s[P_DER + PS_HAVE_SINCE] = 0.0
    s[S_HAVE_QUIET] = 0.0
    if stuck_too:
        s[P_STUCK + PS_HAVE_SINCE] = 0.0


_JIT = jit_together(globals(), ("healthy_rate", "stuck_step", "synthetic_step",
                                "quiet_step", "pitot_moved", "blame_pitot",
                                "magnitude_thresholds", "high_step", "derivative_step",
                                "low_step", "dead_hit", "jump_hit",
                                "limits_interrupt"))


def dead_detail(s, v_lift: float) -> dict:
    """What a ``dead`` event reports: V_lift and the margin (z_high) [m/s]."""
    return {"lift_airspeed_mps": float(v_lift), "dead_margin_mps": float(s[S_Z_HIGH])}


def jump_detail(s, c, v_lift: float) -> dict:
    """What a ``jump`` event reports: V_lift and the margin (jump_gain z_high) [m/s]."""
    return {"lift_airspeed_mps": float(v_lift),
            "jump_margin_mps": float(c[C_JUMP_GAIN] * s[S_Z_HIGH])}


def rate_threshold(s) -> float:
    """This sample's derivative threshold z_der [m/s^2]."""
    return float(s[S_Z_DER])
