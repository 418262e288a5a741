"""The pitot residual r = V_pitot - V_synthetic, filtered, and what it learns about its
own noise: the unit every pitot criterion reads.

* the filtered residual and its rate (criteria.signal_update: 2nd-order Butterworth at
  ``lowpass_hz``, paper Section VI.A), with the healthy RMS of both (signal_learn);
* ``dev_rms``: the healthy RMS of the filtered residual around the CUSUM's baseline
  (the estimator's own bias), time constant DEV_RMS_TAU_S: gusts the estimate cannot
  follow stay in the residual, and the magnitude thresholds rise with it;
* ``lr_sigma``: its long-run sigma, sqrt(2 LR_TAU_S Var(EMA_LR_TAU_S(d))): the CUSUM
  and the GLR weight samples by dt and read sigma^2 as the variance per second (the
  spectral density at zero frequency, glr.py); a residual correlated over T seconds
  has 2 T s^2 there, not s^2, and its sums would grow like a drift;
* ``sigma_total``: sqrt(sigma_synthetic^2 + noise^2), noise the largest of the
  configured floor (GlrSection.noise_mps), dev_rms and lr_sigma;
* ``glr_sigma``: the GLR's: sqrt(sigma_synthetic^2 + lr_sigma^2) once lr_sigma is
  known, ``sigma_total`` before and where the caller keeps the floor;
* ``cusum_sigma``: sigma_total with dev_rms and lr_sigma as they were NOISE_DELAY_S
  ago where that was lower (a ring of snapshots, ``noise_snapshot``): the CUSUM's. The
  noise learns from the samples the CUSUM judges, and a drift that grows over tens of
  seconds was learnt as noise that kept the CUSUM quiet.

Plain Python on float arrays (the state and the configuration below), compiled with
the other pitot units where numba runs (compiled.jit_together).
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.compiled import jit_together
from synthair_companion.core.butterworth import MAX_FRACTION
from synthair_companion.monitors.config import PitotSection
from synthair_companion.monitors.criteria import (
    SIG_DERIVATIVE,
    SIG_LEARNT_S,
    SIG_MS,
    SIG_SIZE,
    SIG_VALUE,
    SIG_VS,
    SIGNAL_RMS_TAU_S,
    SIGNAL_WARMUP_S,
    pmax,
    pmin,
    ring_newest,
    ring_slot,
    signal_learn,
    signal_update,
)

#: Time constant and warm-up of the healthy residual-deviation RMS [s].
DEV_RMS_TAU_S = 60.0
DEV_RMS_WARMUP_S = 10.0
#: Time constant of the low-pass whose healthy variance gives the long-run variance
#: [s]: for an exponential autocorrelation of time constant T, 2 tau Var(EMA_tau) =
#: 2 T s^2 tau / (tau + T); 10 s is long against the real flight's correlation (about
#: 1 s) and short enough to be learnt within the first 20 s of verdicts (how 5 s and
#: 20 s did: ``git log -S LR_TAU_S``).
LR_TAU_S = 10.0
#: The CUSUM reads the noise as it was this long ago [s] where that was lower
#: (``cusum_sigma``): as ``drift``'s delay, a drift is judged against a noise it has not
#: yet had time to teach.
NOISE_DELAY_S = 30.0
#: ... once that snapshot had learnt this long [s]; a younger one is read as it is now
#: (a noise learnt on a flight's first seconds of verdicts, read late, was too low for
#: the turbulence that followed). Half of DEV_RMS_TAU_S, so that the delay applies a
#: minute into the verdicts.
NOISE_MATURE_S = 30.0

# ---------------------------------------------------------------- state layout
S_SIG = 0  # the filtered signal's block (criteria.SIG_*, SIG_SIZE slots)
S_DEV_MS = S_SIG + SIG_SIZE  # mean square of rf - the CUSUM baseline [m^2/s^2]
S_DEV_N = S_DEV_MS + 1  # time it has learnt [s]
S_LR_Y = S_DEV_MS + 2  # EMA_LR_TAU_S of rf - the CUSUM baseline [m/s]
S_LR_N = S_DEV_MS + 3  # time that EMA has run [s]
S_LR_MS = S_DEV_MS + 4  # the EMA's mean square [m^2/s^2]
S_LR_M = S_DEV_MS + 5  # time the mean square has learnt [s]
S_BAD_CUTOFF = S_DEV_MS + 6  # the low-pass could not be designed (PitotMonitor raises)
S_NEXT_SNAP = S_DEV_MS + 7  # time of the next snapshot of the noise [s]
S_SNAP_I = S_DEV_MS + 8  # the ring slot it goes to
# the ring of snapshots (RING_N slots of RING_W values), one every
# NOISE_DELAY_S / (RING_N - 2): time, dev_ms, dev_n, lr_ms, lr_m as they were then
S_RING = S_DEV_MS + 9
RING_N = 8
RING_W = 5
R_T, R_DEV_MS, R_DEV_N, R_LR_MS, R_LR_M = range(RING_W)  # R_T first (criteria.ring_slot)
N_STATE = S_RING + RING_N * RING_W
#: name -> first slot, and the blocks' sizes
STATE = {"sig": S_SIG, "dev_ms": S_DEV_MS, "dev_n": S_DEV_N, "lr_y": S_LR_Y,
         "lr_n": S_LR_N, "lr_ms": S_LR_MS, "lr_m": S_LR_M, "bad_cutoff": S_BAD_CUTOFF,
         "next_snap": S_NEXT_SNAP, "snap_i": S_SNAP_I, "ring": S_RING}
BLOCKS = {S_SIG: SIG_SIZE, S_RING: RING_N * RING_W}

# ---------------------------------------------------------------- configuration layout
(C_LOWPASS_HZ, C_MAX_FRACTION, C_RMS_TAU, C_WARMUP, C_NOISE_FLOOR, C_DEV_TAU,
 C_DEV_WARMUP, C_LR_TAU, C_TWO, C_DELAY, C_MATURE) = range(11)
N_CONFIG = 11
CONFIG = {"lowpass_hz": C_LOWPASS_HZ, "max_fraction": C_MAX_FRACTION,
          "rms_tau_s": C_RMS_TAU, "warmup_s": C_WARMUP, "noise_floor": C_NOISE_FLOOR,
          "dev_tau_s": C_DEV_TAU, "dev_warmup_s": C_DEV_WARMUP, "lr_tau_s": C_LR_TAU,
          "two": C_TWO, "delay_s": C_DELAY, "mature_s": C_MATURE}


def residual_config(cfg: PitotSection) -> np.ndarray:
    """The configuration array of the residual (``lowpass_hz``, the noise floor
    ``glr.noise_mps``) and its constants. ``two``: the exponent of sigma^2 (a literal
    2 compiles to x * x, which differs from libm's pow(x, 2) in about one value in a
    thousand)."""
    c = np.zeros(N_CONFIG)
    c[C_LOWPASS_HZ] = cfg.lowpass_hz
    c[C_MAX_FRACTION] = MAX_FRACTION
    c[C_RMS_TAU] = SIGNAL_RMS_TAU_S
    c[C_WARMUP] = SIGNAL_WARMUP_S
    c[C_NOISE_FLOOR] = cfg.glr.noise_mps
    c[C_DEV_TAU] = DEV_RMS_TAU_S
    c[C_DEV_WARMUP] = DEV_RMS_WARMUP_S
    c[C_LR_TAU] = LR_TAU_S
    c[C_TWO] = 2.0
    c[C_DELAY] = NOISE_DELAY_S
    c[C_MATURE] = NOISE_MATURE_S
    return c


def residual_state() -> np.ndarray:
    """A fresh state: nothing filtered or learnt, every snapshot slot empty (+inf)."""
    s = np.zeros(N_STATE)
    s[S_NEXT_SNAP] = -math.inf
    for j in range(RING_N):
        s[S_RING + j * RING_W + R_T] = math.inf
    return s


def residual_update(s, c, t_s, r):
    """One residual sample: the filtered value rf [m/s]. A cutoff the low-pass cannot
    have sets S_BAD_CUTOFF (rf is NaN)."""
    y, designed = signal_update(s, S_SIG, c[C_LOWPASS_HZ], c[C_MAX_FRACTION], t_s, r)
    if not designed:
        s[S_BAD_CUTOFF] = 1.0
    return y


def residual_rate(s):
    """The filtered residual's rate drf [m/s^2] (finite difference)."""
    return s[S_SIG + SIG_DERIVATIVE]


def rate_rms(s):
    """The healthy RMS of that rate [m/s^2]."""
    return math.sqrt(s[S_SIG + SIG_MS])


def rate_known(s, c):
    """The rate's RMS has learnt for SIGNAL_WARMUP_S."""
    return s[S_SIG + SIG_LEARNT_S] >= c[C_WARMUP]


def residual_learn(s, c, dt):
    """Fold this sample into the healthy RMS of the value and the rate."""
    signal_learn(s, S_SIG, c[C_RMS_TAU], dt)


def noise_known(s, c):
    """``dev_rms`` has learnt for DEV_RMS_WARMUP_S."""
    return s[S_DEV_N] >= c[C_DEV_WARMUP]


def dev_rms(s, c):
    """RMS of the healthy filtered residual around its baseline [m/s], once known."""
    return math.sqrt(s[S_DEV_MS]) if s[S_DEV_N] >= c[C_DEV_WARMUP] else 0.0


def lr_sigma(s, c):
    """Long-run sigma of the healthy residual around its baseline [m/s], once known:
    sqrt(2 tau Var(low-pass_tau(d))), tau = LR_TAU_S (the module text)."""
    if s[S_LR_M] < c[C_DEV_WARMUP]:
        return 0.0
    return math.sqrt(2.0 * c[C_LR_TAU] * s[S_LR_MS])


def noise_snapshot(s, c, t_s):
    """Keep dev_rms's and lr_sigma's learning as it is now in the ring, one snapshot
    every NOISE_DELAY_S / (RING_N - 2) (``cusum_sigma`` reads the one NOISE_DELAY_S
    old)."""
    o = ring_slot(s, S_NEXT_SNAP, S_SNAP_I, S_RING, RING_N, RING_W, t_s,
                  c[C_DELAY] / (RING_N - 2))
    if o >= 0:
        s[o + R_DEV_MS] = s[S_DEV_MS]
        s[o + R_DEV_N] = s[S_DEV_N]
        s[o + R_LR_MS] = s[S_LR_MS]
        s[o + R_LR_M] = s[S_LR_M]


def total_sigma(c, sigma, dev, lr):
    """sqrt(sigma^2 + noise^2) [m/s], noise the floor, ``dev`` or ``lr``, whichever is
    largest."""
    noise = pmax(pmax(c[C_NOISE_FLOOR], dev), lr)
    return math.sqrt(sigma ** c[C_TWO] + noise ** c[C_TWO])


def sigma_total(s, c, sigma):
    """``total_sigma`` of dev_rms and lr_sigma: the GLR's where lr_sigma cannot stand
    alone (``glr_sigma``)."""
    return total_sigma(c, sigma, dev_rms(s, c), lr_sigma(s, c))


def glr_sigma(s, c, sigma, floor):
    """The GLR's sigma [m/s]. Its white-noise model reads sigma^2 as the variance per
    second (glr.py), which lr_sigma measures; dev_rms is an RMS, and a broadband pitot
    noise has a larger RMS than variance per second (the SITL plane's: 1.2 against
    0.5-0.85 m/s), and read as one it held that log's -2.5 m/s^2 ramps back 0.2-0.8 s.
    The floor and dev_rms (``sigma_total``) stand before lr_sigma is known, and where
    the caller says ``floor``: the estimate's error has transients that no steady
    flight's noise holds (runner: a force model, whose transition and failing inputs
    move it before any monitor can name them; hover rotors turned within the window)."""
    lr = lr_sigma(s, c)
    if lr > 0.0 and not floor:
        return math.sqrt(sigma ** c[C_TWO] + lr ** c[C_TWO])
    return total_sigma(c, sigma, dev_rms(s, c), lr)


def cusum_sigma(s, c, t_s, sigma):
    """``sigma_total`` for the CUSUM, with dev_rms and lr_sigma each the lower of now
    and NOISE_DELAY_S ago (the newest snapshot at least that old, if it had learnt
    NOISE_MATURE_S by then): both learn while the CUSUM's sum is low, and a drift that
    grows over tens of seconds was learnt as noise that kept the sum low (the SITL
    plane, -0.1 m/s^2: lr_sigma 0.70 -> 4.8 m/s in 40 s, the sum never above 3.5 of
    its 15). A noise that falls counts at once; a younger one, learnt on a flight's
    first verdicts, as it is now (read 30 s late it was too low for the turbulence that
    followed: healthy suspects)."""
    dev, lr = dev_rms(s, c), lr_sigma(s, c)
    o = ring_newest(s, S_RING, RING_N, RING_W, t_s - c[C_DELAY])
    if o >= 0:
        if s[o + R_DEV_N] >= c[C_MATURE]:
            dev = pmin(dev, math.sqrt(s[o + R_DEV_MS]))
        if s[o + R_LR_M] >= c[C_MATURE]:
            lr = pmin(lr, math.sqrt(2.0 * c[C_LR_TAU] * s[o + R_LR_MS]))
    return total_sigma(c, sigma, dev, lr)


def deviation_learn(s, c, d, dt):
    """Fold d = rf - baseline into dev_rms and lr_sigma (the caller gates: healthy, the
    CUSUM's sum below a quarter of its threshold, as its baseline is learnt)."""
    s[S_DEV_N] += dt
    s[S_DEV_MS] += dt / pmin(s[S_DEV_N], c[C_DEV_TAU]) * (d * d - s[S_DEV_MS])
    s[S_LR_N] += dt
    s[S_LR_Y] += pmin(dt / c[C_LR_TAU], 1.0) * (d - s[S_LR_Y])
    if s[S_LR_N] >= c[C_LR_TAU]:
        s[S_LR_M] += dt
        s[S_LR_MS] += dt / pmin(s[S_LR_M], c[C_DEV_TAU]) * (
            s[S_LR_Y] * s[S_LR_Y] - s[S_LR_MS])


_JIT = jit_together(globals(), (
    "residual_update", "residual_rate", "rate_rms", "rate_known", "residual_learn",
    "noise_known", "dev_rms", "lr_sigma", "noise_snapshot", "total_sigma", "sigma_total",
    "glr_sigma", "cusum_sigma", "deviation_learn"))


class ResidualView:
    """The filtered residual's readings (read-only)."""

    __slots__ = ("_st", "_cfg")

    def __init__(self, st, cfg):
        self._st, self._cfg = st, cfg

    @property
    def value(self) -> float:
        return float(self._st[S_SIG + SIG_VALUE])

    @property
    def derivative(self) -> float:
        return float(self._st[S_SIG + SIG_DERIVATIVE])

    @property
    def noise_known(self) -> bool:
        return bool(rate_known(self._st, self._cfg))

    @property
    def derivative_rms(self) -> float:
        return rate_rms(self._st)

    @property
    def value_rms(self) -> float:
        return math.sqrt(self._st[S_SIG + SIG_VS]) if self.noise_known else 0.0
