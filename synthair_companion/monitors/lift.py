"""Lift-implied airspeed: a second, gust-aware reference for the pitot monitor.

The synthetic airspeed comes from GNSS and inertia, so it cannot see gusts: a gust
moves the pitot and not the estimate, and the pitot residual carries the along-track
turbulence (on the shared real flight, healthy drops of 3-4 m/s within 1.5 s). The
wing sees the same gust the pitot does. In wing-borne flight the specific force
normal to the wing is the lift over the mass (Wenz & Johansen Eq. 7-8):

    f_z = -V_a^2 (rho S / 2 m) (C_L0 + alpha C_La)                          (Eq. 8)

With theta = (rho S / 2 m) (C_L0, C_La) learnt online by recursive least squares on
y = -f_z / V_pitot^2 = theta . (1, alpha) while the pitot is healthy (the paper
estimates the same two coefficients in its MHE; a forgetting time constant lets them
follow density and configuration), the lift-implied airspeed is

    V_lift = sqrt(-f_z / (theta . (1, alpha)))

and ``gap = V_lift - V_pitot`` stays small through gusts (the lift rises and falls
with V^2) but grows with a pitot that reads low while the wing still flies. Vertical
gusts and vibration make the gap noisy: its healthy RMS is learnt, and the reference
is only offered where that RMS is small (an accelerometer drowned in vibration, such
as the SITL plane's, turns it off: ``max_rms_mps``).

All signals are low-passed (2nd-order Butterworth, ``lowpass_hz``) at the pitot
sample times; alpha is the estimate's angle of attack.

The ``lift`` criterion (LiftSection) is this module's unit: the reference
(``lift_reference``, ``rls``), its update on a pitot sample (``lift_update``) and the
test (``lift_test``), on a configuration and a state array of their own. Plain Python,
compiled with the other pitot units.
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.compiled import jit_together
from synthair_companion.core.butterworth import LP_PRIMED, LP_SIZE, MAX_FRACTION, adaptive_lowpass
from synthair_companion.monitors.config import LiftSection
from synthair_companion.monitors.criteria import (
    PS_HAVE_SINCE,
    PS_SIZE,
    held_block,
    persist_block,
    pmax,
    pmin,
)
from synthair_companion.monitors.residual import DEV_RMS_TAU_S, DEV_RMS_WARMUP_S

G0 = 9.80665


#: The lift fit's prior (theta in 1/m: about a 0.035 1/m small UAV, zero slope; weak,
#: covariance diag(1, 1)) and the time constant of the healthy gap's mean square [s].
PRIOR_TH0 = 0.035
PRIOR_TH1 = 0.0
PRIOR_P = (1.0, 0.0, 1.0)
RMS_TAU_S = 60.0
#: The lift test's residual baseline [s] (as the GLR's), and its longest hold [s].
BASELINE_TAU_S = 10.0
HOLD_S = 3.0

#: ``lift_test``'s results: no hit, the suspect level, the failed level
NO_HIT, HIT_SUSPECT, HIT_FAILED = 0, 1, 2

# ---------------------------------------------------------------- state layout
# the reference: its clock, the fit theta and its covariance P, how long it has learnt,
# the healthy gap's mean square, the gap V_lift - V_pitot and V_lift of this sample
(S_PREV_T, S_HAVE_PREV_T, S_TH0, S_TH1, S_P00, S_P01, S_P11, S_LEARNT_S, S_MS, S_MS_N,
 S_GAP, S_HAVE_GAP, S_VLIFT) = range(13)
# the test: its joint score c, clock, residual baseline, hold, the drop's healthy mean
# square, whether it was offered at this sample, its persistence block
(S_C, S_T, S_HAVE_T, S_BASE, S_HAVE_BASE, S_HOLD_S, S_DEV_MS, S_DEV_N,
 S_OFFERED) = range(13, 22)
S_P = 22
# the numbers its event reports (written when it fires)
(S_E_GAP_RMS, S_E_SCORE, S_E_GAP_THRESHOLD, S_E_DROP, S_E_DEV_THRESHOLD,
 S_E_DEV_RMS) = range(S_P + PS_SIZE, S_P + PS_SIZE + 6)
# the low-passes of f_z, V_pitot and alpha (butterworth.adaptive_lowpass's blocks)
S_LP_FZ = S_E_DEV_RMS + 1
S_LP_V = S_LP_FZ + LP_SIZE
S_LP_A = S_LP_V + LP_SIZE
S_BAD_CUTOFF = S_LP_A + LP_SIZE  # a low-pass could not be designed (PitotMonitor raises)
S_PF = S_BAD_CUTOFF + 1  # the failed level's persistence block
N_STATE = S_PF + PS_SIZE
STATE = {n[2:].lower(): i for n, i in dict(globals()).items()
         if n.startswith("S_") and isinstance(i, int)}
BLOCKS = {S_P: PS_SIZE, S_PF: PS_SIZE, S_LP_FZ: LP_SIZE, S_LP_V: LP_SIZE, S_LP_A: LP_SIZE}

# ---------------------------------------------------------------- configuration layout
(C_ENABLED, C_LOWPASS_HZ, C_MAX_FRACTION, C_TAU, C_MIN_FZ, C_WARMUP, C_RMS_TAU,
 C_MAX_HOVER_RPM, C_MAX_RMS, C_K_SIGMA, C_MIN_MPS, C_TIME, C_BASELINE_TAU, C_HOLD,
 C_DEV_TAU, C_DEV_WARMUP, C_LOW_THRESHOLD, C_DEG2RAD, C_FAILED_K_SIGMA,
 C_FAILED_TIME) = range(20)
N_CONFIG = 20
CONFIG = {n[2:].lower(): i for n, i in dict(globals()).items()
          if n.startswith("C_") and isinstance(i, int)}


def lift_config(cfg: LiftSection, low_threshold_mps: float) -> np.ndarray:
    """The configuration array of ``[monitors.pitot.lift]``, this module's constants and
    the ``low`` criterion's threshold (the drop's healthy RMS learns below it)."""
    c = np.zeros(N_CONFIG)
    c[C_ENABLED] = 1.0 if cfg.enabled else 0.0
    c[C_LOWPASS_HZ] = cfg.lowpass_hz
    c[C_MAX_FRACTION] = MAX_FRACTION
    c[C_TAU] = cfg.tau_s
    c[C_MIN_FZ] = cfg.min_load_g * G0
    c[C_WARMUP] = cfg.warmup_s
    c[C_RMS_TAU] = RMS_TAU_S
    c[C_MAX_HOVER_RPM] = cfg.max_hover_rpm
    c[C_MAX_RMS] = cfg.max_rms_mps
    c[C_K_SIGMA] = cfg.k_sigma
    c[C_MIN_MPS] = cfg.min_mps
    c[C_TIME] = cfg.time_s
    c[C_BASELINE_TAU] = BASELINE_TAU_S
    c[C_HOLD] = HOLD_S
    c[C_DEV_TAU] = DEV_RMS_TAU_S
    c[C_DEV_WARMUP] = DEV_RMS_WARMUP_S
    c[C_LOW_THRESHOLD] = low_threshold_mps
    c[C_DEG2RAD] = math.pi / 180.0  # math.radians' factor
    c[C_FAILED_K_SIGMA] = cfg.failed_k_sigma
    c[C_FAILED_TIME] = cfg.failed_time_s
    return c


def lift_state() -> np.ndarray:
    """A fresh state: nothing learnt but the fit's prior."""
    s = np.zeros(N_STATE)
    s[S_TH0], s[S_TH1] = PRIOR_TH0, PRIOR_TH1
    s[S_P00], s[S_P01], s[S_P11] = PRIOR_P
    return s


def _lowpass(s, o, c, x, dt):
    """butterworth.adaptive_lowpass on the block at ``o``; a cutoff the filter cannot
    have sets S_BAD_CUTOFF and gives NaN."""
    y, designed = adaptive_lowpass(s, o, c[C_LOWPASS_HZ], c[C_MAX_FRACTION], x, dt)
    if not designed:
        s[S_BAD_CUTOFF] = 1.0
    return y


def rls(s, c, dt, y, a):
    """Exponentially forgetting RLS on y = th0 + th1 a (forgetting exp(-dt/tau));
    r: the measurement noise of y relative to its size (the scale of theta)."""
    lam = math.exp(-dt / c[C_TAU])
    p00, p01, p11 = s[S_P00] / lam, s[S_P01] / lam, s[S_P11] / lam
    r = 1e-6
    ph0 = p00 + p01 * a
    ph1 = p01 + p11 * a
    sa = ph0 + ph1 * a + r
    k0, k1 = ph0 / sa, ph1 / sa
    e = y - (s[S_TH0] + s[S_TH1] * a)
    s[S_TH0] += k0 * e
    s[S_TH1] += k1 * e
    s[S_P00] = p00 - k0 * ph0
    s[S_P01] = p01 - k0 * ph1
    s[S_P11] = p11 - k1 * ph1
    s[S_LEARNT_S] += dt


def lift_reference(s, c, t_s, pitot, fz_in, alpha_rad, wingborne, learn):
    """The reference (Eq. 8) on one sample: V_lift in S_VLIFT and the gap V_lift -
    V_pitot [m/s] in S_GAP (S_HAVE_GAP 0.0: none here, not wing-borne, under
    ``min_load_g`` or not yet fitted); fits theta while ``learn``."""
    have_prev = s[S_HAVE_PREV_T] != 0.0
    dt = t_s - s[S_PREV_T] if have_prev else 0.0
    s[S_PREV_T], s[S_HAVE_PREV_T] = t_s, 1.0
    if not (0.0 < dt and dt < 1.0):
        s[S_LP_FZ + LP_PRIMED] = 0.0
        s[S_LP_V + LP_PRIMED] = 0.0
        s[S_LP_A + LP_PRIMED] = 0.0
        dt = 0.0
    fz = _lowpass(s, S_LP_FZ, c, fz_in, dt)
    v = _lowpass(s, S_LP_V, c, pitot, dt)
    a = _lowpass(s, S_LP_A, c, alpha_rad, dt)
    s[S_HAVE_GAP] = 0.0
    if not wingborne or -fz < c[C_MIN_FZ] or v < 1.0:
        return
    k = s[S_TH0] + s[S_TH1] * a
    if s[S_LEARNT_S] >= c[C_WARMUP] / 2 and k > 1e-5:
        s[S_VLIFT] = math.sqrt(-fz / k)
        s[S_GAP] = s[S_VLIFT] - v
        s[S_HAVE_GAP] = 1.0
    if learn and dt > 0.0:
        rls(s, c, dt, -fz / (v * v), a)
        if s[S_HAVE_GAP] != 0.0:
            gap = s[S_GAP]
            s[S_MS_N] += dt
            w = dt / pmin(s[S_MS_N], c[C_RMS_TAU])
            s[S_MS] += w * (gap * gap - s[S_MS])


def lift_update(s, c, t_s, pitot, fz, have_fz, hover, have_hover, alpha_deg, learn):
    """The reference on a pitot sample: True when it ran (its gap, or None, then in
    S_GAP / S_HAVE_GAP); False: disabled or no f_z, S_GAP left as it was. Wing-borne:
    hover rotors (where there are any) at most ``max_hover_rpm``."""
    if c[C_ENABLED] == 0.0 or not have_fz:
        return False
    wingborne = not have_hover or hover <= c[C_MAX_HOVER_RPM]
    lift_reference(s, c, t_s, pitot, fz, alpha_deg * c[C_DEG2RAD], wingborne, learn)
    return True


def lift_test(s, c, t_s, pitot, rf, faulty, noise_known, converging, fz, have_fz,
              hover, have_hover, alpha_deg):
    """The ``lift`` criterion: both references say the pitot is low. NO_HIT, HIT_SUSPECT
    (the joint score at ``k_sigma`` for ``time_s``) or HIT_FAILED (at
    ``failed_k_sigma`` for ``failed_time_s``: the two stages, one score); its event's
    numbers in the S_E_ slots wherever the score reaches 1.

    Its residual baseline (the estimator's slow bias, time constant BASELINE_TAU_S)
    and the lift fit hold still while a drop builds up, so a fault is not absorbed
    into them, but for HOLD_S at most: this test is for fast faults, and a hold that
    never ends would make its own drop. The drop's threshold is ``k_sigma`` times the
    healthy RMS of the drop itself (residual minus this baseline), learnt on the
    samples the lift fit learns from."""
    have_t = s[S_HAVE_T] != 0.0
    dt = t_s - s[S_T] if have_t else 0.0
    s[S_T], s[S_HAVE_T] = t_s, 1.0
    if s[S_HAVE_BASE] == 0.0 or not (0.0 < dt and dt < 1.0):
        s[S_BASE], s[S_HAVE_BASE] = rf, 1.0
    dev = rf - s[S_BASE]
    building = s[S_C] >= 0.5
    if building:
        s[S_HOLD_S] += dt
    else:
        s[S_HOLD_S] = 0.0
    hold = building and s[S_HOLD_S] < c[C_HOLD]
    if not hold and not faulty:
        s[S_BASE] += pmin(dt / c[C_BASELINE_TAU], 1.0) * (rf - s[S_BASE])
    learn = not faulty and not hold and abs(dev) < c[C_LOW_THRESHOLD]
    if learn and 0.0 < dt and dt < 1.0:
        s[S_DEV_N] += dt
        w = dt / pmin(s[S_DEV_N], c[C_DEV_TAU])
        s[S_DEV_MS] += w * (dev * dev - s[S_DEV_MS])
    have_gap = (lift_update(s, c, t_s, pitot, fz, have_fz, hover, have_hover, alpha_deg,
                            learn) and s[S_HAVE_GAP] != 0.0)
    gap = s[S_GAP]
    have_rms = s[S_MS_N] >= c[C_WARMUP] / 2
    gap_rms = math.sqrt(s[S_MS]) if have_rms else 0.0
    if (not have_gap or not have_rms or gap_rms > c[C_MAX_RMS]
            or not noise_known or s[S_DEV_N] < c[C_DEV_WARMUP] or converging):
        s[S_C] = 0.0
        s[S_OFFERED] = 0.0
        persist_block(s, S_P, t_s, False, c[C_TIME])
        persist_block(s, S_PF, t_s, False, c[C_FAILED_TIME])
        return NO_HIT
    s[S_OFFERED] = 1.0
    # each reference on its own: the pitot below the synthetic airspeed by z_dev (a
    # gust does that too) and below the lift-implied airspeed by z_gap (a gust does
    # not: the wing sees it); a fault does both. dev is taken around a 10 s baseline,
    # so its spread is its own RMS, not residual.dev_rms (around the CUSUM's 60 s one).
    dev_rms = math.sqrt(s[S_DEV_MS])
    z_dev = pmax(c[C_MIN_MPS], c[C_K_SIGMA] * dev_rms)
    z_gap = pmax(c[C_MIN_MPS], c[C_K_SIGMA] * gap_rms)
    score = pmin(-dev / z_dev, gap / z_gap)
    s[S_C] = score
    zf_dev = pmax(c[C_MIN_MPS], c[C_FAILED_K_SIGMA] * dev_rms)
    zf_gap = pmax(c[C_MIN_MPS], c[C_FAILED_K_SIGMA] * gap_rms)
    failed = persist_block(s, S_PF, t_s, pmin(-dev / zf_dev, gap / zf_gap) >= 1.0,
                           c[C_FAILED_TIME])
    suspect = persist_block(s, S_P, t_s, score >= 1.0, c[C_TIME])
    if failed:
        z_dev, z_gap = zf_dev, zf_gap
    elif score < 1.0:
        return NO_HIT
    s[S_E_GAP_RMS] = gap_rms
    s[S_E_SCORE] = score
    s[S_E_GAP_THRESHOLD] = z_gap
    s[S_E_DROP] = -dev
    s[S_E_DEV_THRESHOLD] = z_dev
    s[S_E_DEV_RMS] = dev_rms
    return HIT_FAILED if failed else HIT_SUSPECT if suspect else NO_HIT


def lift_interrupt(s):
    """The test's condition no longer holds (suspended or cleared)."""
    s[S_P + PS_HAVE_SINCE] = 0.0
    s[S_PF + PS_HAVE_SINCE] = 0.0


def lift_offered(s):
    """The test was offered at this sample (fitted, quiet, the filter converged): the
    gap and V_lift are this sample's."""
    return s[S_OFFERED] != 0.0 and s[S_HAVE_GAP] != 0.0


def lift_confirms(s):
    """Both references say the pitot is low at this sample (the joint score at the
    suspect level, without its persistence)."""
    return s[S_OFFERED] != 0.0 and s[S_C] >= 1.0


def lift_vlift(s):
    """V_lift [m/s] of this sample (valid where ``lift_offered``)."""
    return s[S_VLIFT]


def lift_quiet(s, c, max_rms):
    """The gap exists here and its healthy RMS is learnt and at most ``max_rms``."""
    return (s[S_HAVE_GAP] != 0.0 and s[S_MS_N] >= c[C_WARMUP] / 2
            and math.sqrt(s[S_MS]) <= max_rms)


def lift_gap(s):
    """The gap V_lift - V_pitot [m/s] (valid where S_HAVE_GAP)."""
    return s[S_GAP]


_JIT = jit_together(globals(), ("_lowpass", "rls", "lift_reference", "lift_update",
                                "lift_test", "lift_interrupt", "lift_offered", "lift_confirms",
                                "lift_vlift", "lift_quiet", "lift_gap"))


def lift_detail(s) -> dict:
    """What a ``lift`` event reports, from the state of the sample that fired."""
    return {"lift_gap_mps": float(s[S_GAP]), "lift_gap_rms_mps": float(s[S_E_GAP_RMS]),
            "lift_score": float(s[S_E_SCORE]),
            "lift_gap_threshold_mps": float(s[S_E_GAP_THRESHOLD]),
            "lift_residual_drop_mps": float(s[S_E_DROP]),
            "lift_residual_threshold_mps": float(s[S_E_DEV_THRESHOLD]),
            "lift_residual_rms_mps": float(s[S_E_DEV_RMS])}


def lift_held(s, failed: bool = False) -> float:
    """How long the test's condition (the failed level's with ``failed``) has held [s]."""
    return float(held_block(s, S_PF if failed else S_P))


def lift_score(s) -> float | None:
    """The joint score at the last sample (1.0: the threshold), or None where the test
    was not offered."""
    return float(s[S_C]) if s[S_OFFERED] != 0.0 else None


class LiftView:
    """The lift reference's readings (read-only)."""

    __slots__ = ("_st", "_cfg")

    def __init__(self, st, cfg):
        self._st, self._cfg = st, cfg

    @property
    def gap_mps(self) -> float | None:
        return float(self._st[S_GAP]) if self._st[S_HAVE_GAP] else None

    @property
    def v_lift_mps(self) -> float | None:
        return float(self._st[S_VLIFT]) if self._st[S_HAVE_GAP] else None

    @property
    def gap_rms_mps(self) -> float | None:
        st = self._st
        if st[S_MS_N] >= self._cfg[C_WARMUP] / 2:
            return math.sqrt(st[S_MS])
        return None
