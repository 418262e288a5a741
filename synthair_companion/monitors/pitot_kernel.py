"""The pitot monitor's numeric core (``PitotMonitor.sample``): one source, compiled by
numba where it can run, run as plain Python where it cannot.

A pitot sample runs the residual low-pass and its noise RMS, the ramp GLR (window,
periodic evaluation, baseline), the CUSUM, the lift reference (three low-passes and an
RLS fit), the lift test, the dead-pitot test, the drift criterion (drift.py) and six
persistence criteria. The state is one float array (plus the GLR window's 3 x n array)
and the configuration another; ``pitot_compiled.py`` builds them and reads them back.
It returns which criterion fired (or that a latched fault cleared) and why verdicts
are suspended; ``PitotMonitor`` builds the events, and only when one fires.

The functions are written for numba and read as Python: a ``None`` is a 0.0 in the
slot's ``HAVE_`` flag; Python's ``min``/``max`` are ``_pmin``/``_pmax`` (the first
argument unless the second compares smaller/larger, so NaN behaves as in Python);
``x ** 2`` takes its exponent from the configuration (a literal 2 would compile to
``x * x``, which differs from libm's ``pow(x, 2)`` in about one value in a thousand),
so the compiled and the plain runs give the same numbers
(tests/acceptance/test_compiled_paths.py). ``plain_sample_kernel`` is the plain run
in a namespace of its own, for that test; ``sample_kernel`` is what the monitor calls.

The GLR evaluation (``glr.glr_evaluate``), the adaptive low-pass
(``butterworth.adaptive_lowpass``) and the drift criterion (``drift.drift_step``) are
each one function of their own module, compiled into this kernel (its cache follows
every source of the package: compiled.py).
"""

from __future__ import annotations

import math
import types

from synthair_companion.compiled import HAVE_NUMBA, njit
from synthair_companion.core.butterworth import (
    LP_PRIMED,
    LP_SIZE,
    adaptive_lowpass,
    adaptive_lowpass_compiled,
)
from synthair_companion.monitors.criteria import (
    held,
    held_compiled,
    persist,
    persist_compiled,
    signal_learn,
    signal_learn_compiled,
    signal_update,
    signal_update_compiled,
)
from synthair_companion.monitors.drift import C_LIFT_MAX_RMS as DC_LIFT_MAX_RMS
from synthair_companion.monitors.drift import C_MIN_COURSE as DC_MIN_COURSE
from synthair_companion.monitors.drift import S_HELD as DS_HELD
from synthair_companion.monitors.drift import S_LATCHED as DS_LATCHED
from synthair_companion.monitors.drift import (
    drift_settled,
    drift_settled_compiled,
    drift_step,
    drift_step_compiled,
)
from synthair_companion.monitors.glr import glr_evaluate

# ---------------------------------------------------------------- state layout
# numba reads module constants, not dict entries: hence one name per slot.
# PitotMonitor's own state
M_FAULTY = 0
M_LAST_READING = 1
M_HAVE_LAST_READING = 2
M_PREV_T = 3
M_HAVE_PREV_T = 4
M_DEV_MS = 5
M_DEV_N = 6
M_LIFT_C = 7
M_LIFT_T = 8
M_HAVE_LIFT_T = 9
M_LIFT_BASE = 10
M_HAVE_LIFT_BASE = 11
M_LIFT_HOLD_S = 12
M_LIFT_DEV_MS = 13
M_LIFT_DEV_N = 14
M_BAD_CUTOFF = 15  # a low-pass could not be designed (PitotMonitor raises)
# persistence blocks (criteria.persist: stuck, high, low, derivative, lift, healthy)
PS_SINCE = 0
PS_HAVE_SINCE = 1
PS_LAST = 2
PS_HAVE_LAST = 3
PS_SIZE = 4
P_STUCK = 16
P_HIGH = 20
P_LOW = 24
P_DER = 28
P_LIFT = 32
P_HEALTHY = 36
# the filtered residual (criteria.py: value, derivative, their healthy RMS)
R_VALUE = 40
R_DERIVATIVE = 41
R_PREV = 42
R_HAVE_PREV = 43
R_PREV_T = 44
R_HAVE_PREV_T = 45
R_MS = 46
R_VS = 47
R_N = 48
R_LEARNT_S = 49
# low-pass blocks (butterworth.adaptive_lowpass's: LP_SIZE slots each)
R_LP = 50
# the CUSUM
C_BASELINE = 62
C_HAVE_BASELINE = 63
C_G_POS = 64
C_G_NEG = 65
C_T = 66
C_LEARNT = 67
# the ramp GLR (the window itself is the separate 3 x n array: rows t [s], d [m/s], dt [s])
G_I0 = 68
G_I1 = 69
G_LAST_T = 70
G_HAVE_LAST_T = 71
G_BASELINE = 72
G_HAVE_BASELINE = 73
G_STATISTIC = 74
G_SLOPE = 75
G_ERROR = 76
G_ONSET = 77
G_NEXT_EVAL = 78
# the lift reference
L_PREV_T = 79
L_HAVE_PREV_T = 80
L_TH0 = 81
L_TH1 = 82
L_P00 = 83
L_P01 = 84
L_P11 = 85
L_LEARNT_S = 86
L_MS = 87
L_MS_N = 88
L_GAP = 89
L_HAVE_GAP = 90
L_LP_FZ = 91
L_LP_V = 103
L_LP_A = 115
# the numbers an event of the last sample reports (written when it fires)
E_RF = 127
E_DRF = 128
E_Z_DER = 129
E_HELD = 130
E_GLR_THRESHOLD = 131
E_CUSUM = 132
E_LIFT_GAP_RMS = 133
E_LIFT_SCORE = 134
E_LIFT_GAP_THRESHOLD = 135
E_LIFT_DROP = 136
E_LIFT_DEV_THRESHOLD = 137
E_LIFT_DEV_RMS = 138
# PitotMonitor's long-run variance (``_lr_y``, ``_lr_n``, ``_lr_ms``, ``_lr_m``)
M_LR_Y = 139
M_LR_N = 140
M_LR_MS = 141
M_LR_M = 142
# the dead-pitot test: the lift reference was offered at this sample (``_lift_offered``),
# V_lift [m/s] (valid with L_HAVE_GAP), and the margin its
# event reports
M_LIFT_OFFERED = 143
L_VLIFT = 144
E_DEAD_MARGIN = 145
# the recovery test's low-pass of the residual (``_rec_y``) and the residual at
# detection (``_rec_d0``)
M_REC_Y = 146
M_HAVE_REC_Y = 147
M_REC_D0 = 148
# the derivative criterion's isolation (``_der_isolated``): the synthetic airspeed at the
# previous sample (``_prev_airspeed``), and the pitot reading and synthetic airspeed
# before the condition started (``_der_p0``, ``_der_s0``)
M_PREV_SYN = 149
M_HAVE_PREV_SYN = 150
M_DER_P0 = 151
M_DER_S0 = 152
N_STATE = 153
#: the blocks: first slot -> size
BLOCKS = {P_STUCK: PS_SIZE, P_HIGH: PS_SIZE, P_LOW: PS_SIZE, P_DER: PS_SIZE,
          P_LIFT: PS_SIZE, P_HEALTHY: PS_SIZE, R_LP: LP_SIZE, L_LP_FZ: LP_SIZE,
          L_LP_V: LP_SIZE, L_LP_A: LP_SIZE}

# ---------------------------------------------------------------- configuration layout
K_STUCK_TOL = 0
K_MIN_AIRSPEED = 1
K_STUCK_TIME = 2
K_LOWPASS_HZ = 3
K_MAX_FRACTION = 4  # the low-passes' cap of the cutoff, as a fraction of the rate
K_RMS_TAU_S = 5  # criteria.SIGNAL_RMS_TAU_S
K_NOISE_WARMUP_S = 6  # criteria.SIGNAL_WARMUP_S
K_GLR_NOISE = 7
K_GLR_THRESHOLD = 8
K_GLR_ENABLED = 9
K_GLR_BOTH = 10
K_GLR_MIN_RATE = 11
K_GLR_MIN_ERROR = 12
K_GLR_WINDOW = 13
K_GLR_BASELINE_TAU = 14
K_GLR_PERIOD = 15
K_GLR_MIN_DURATION = 16
K_CUSUM_K = 17
K_CUSUM_H = 18
K_CUSUM_TAU = 19
K_CUSUM_TWO_SIDED = 20
K_CUSUM_ENABLED = 21
K_HIGH_THRESHOLD = 22
K_HIGH_TIME = 23
K_HIGH_ENABLED = 24
K_LOW_THRESHOLD = 25
K_LOW_TIME = 26
K_LOW_ENABLED = 27
K_DER_THRESHOLD = 28
K_DER_TIME = 29
K_DER_ENABLED = 30
K_NOISE_GAIN = 31
K_HIGH_NOISE_GAIN = 32
K_LOW_NOISE_GAIN = 33
K_SIGMA_GAIN = 34
K_MAX_SIGMA = 35
K_MAX_FLOW_ANGLE = 36
K_RECOVERY_S = 37
K_LIFT_ENABLED = 38
K_LIFT_LOWPASS_HZ = 39
K_LIFT_TAU_S = 40
K_LIFT_MIN_FZ = 41
K_LIFT_WARMUP_S = 42
K_LIFT_RMS_TAU_S = 43
K_LIFT_MAX_HOVER_RPM = 44
K_LIFT_MAX_RMS = 45
K_LIFT_K_SIGMA = 46
K_LIFT_MIN_MPS = 47
K_LIFT_TIME = 48
K_DEV_RMS_TAU_S = 49
K_DEV_RMS_WARMUP_S = 50
K_LIFT_BASELINE_TAU_S = 51
K_LIFT_HOLD_S = 52
K_DEG2RAD = 53  # math.radians' factor, pi / 180
K_TWO = 54  # the exponent of Python's x ** 2 (see the module text)
K_LR_TAU_S = 55  # pitot.LR_TAU_S
K_DEAD_ENABLED = 56
K_DEAD_MAX_READING = 57
K_RECOVERY_LOWPASS_S = 58
K_RECOVERY_K_SIGMA = 59
N_CONFIG = 60

#: name -> index, for Python callers
STATE = {n: i for n, i in globals().items() if n[:2] in ("M_", "P_", "R_", "C_", "G_",
                                                          "L_", "E_")}
CONFIG = {n[2:].lower(): i for n, i in globals().items() if n.startswith("K_")}

# ---------------------------------------------------------------- results
#: suspension reasons (``code & REASON_MASK``); 3 is formatted with the sigma
NO_REASON, NO_ESTIMATE, NOT_JUDGEABLE, SIGMA_HIGH, TOO_SLOW, FLOW_ANGLE = range(6)
REASON_MASK = 7
#: ``code >> EVENT_SHIFT``: the criterion that fired, or a latched fault cleared
EVENT_SHIFT = 4
(EV_NONE, EV_DERIVATIVE, EV_HIGH, EV_LIFT, EV_GLR, EV_LOW, EV_CUSUM, EV_STUCK,
 EV_CLEARED, EV_DEAD, EV_DRIFT) = range(11)
#: result when a low-pass cannot be designed (``butter2_coefficients`` raises)
BAD_CUTOFF = -1
#: result, the state untouched, when the GLR window array has no free column: the
#: caller makes room (``pitot_compiled.make_room``) and calls again
NEED_ROOM = -2


# ---------------------------------------------------------------- helpers
def _pmax_nb(a, b):  # pragma: no cover - compiled
    """Python's ``max(a, b)``: ``a`` unless ``b > a``."""
    return b if b > a else a


def _pmin_nb(a, b):  # pragma: no cover - compiled
    """Python's ``min(a, b)``: ``a`` unless ``b < a``."""
    return b if b < a else a


def _persist_nb(st, o, t_s, condition, time_s):  # pragma: no cover - compiled
    """``criteria.persist`` on the persistence block at ``o``."""
    return _persist_slots(st, o + PS_SINCE, o + PS_LAST, t_s, condition, time_s)


def _held_nb(st, o):  # pragma: no cover - compiled
    """``criteria.held`` on the persistence block at ``o``: how long it has held [s]."""
    return _held_slots(st, o + PS_SINCE, o + PS_LAST)


def _lowpass_nb(st, o, cutoff_hz, max_fraction, x, dt):  # pragma: no cover - compiled
    """butterworth.adaptive_lowpass on the block at ``o``. A cutoff the filter cannot
    have sets M_BAD_CUTOFF and gives NaN."""
    y, designed = _adaptive_lowpass(st, o, cutoff_hz, max_fraction, x, dt)
    if not designed:
        st[M_BAD_CUTOFF] = 1.0
    return y


# ---------------------------------------------------------------- components
def _signal_update_nb(st, cf, t_s, x):  # pragma: no cover - compiled
    """The filtered residual (criteria.signal_update on the block at R_VALUE): its
    value. A cutoff the low-pass cannot have sets M_BAD_CUTOFF (the value is NaN)."""
    y, designed = _sig_update(st, R_VALUE, cf[K_LOWPASS_HZ], cf[K_MAX_FRACTION], t_s, x)
    if not designed:
        st[M_BAD_CUTOFF] = 1.0
    return y


def _learn_noise_nb(st, cf, dt):  # pragma: no cover - compiled
    """criteria.signal_learn on the filtered residual."""
    _sig_learn(st, R_VALUE, cf[K_RMS_TAU_S], dt)


def _cusum_update_nb(st, cf, t_s, residual, sigma, learn):  # pragma: no cover - compiled
    """Two-sided CUSUM (Page 1954) for a slow drift of the pitot residual: the
    statistic max(g+, g-).

        d   = r - b                      b: long-term baseline (the estimator's bias)
        g+ <- max(0, g+ + ( d/sigma - k) dt)
        g- <- max(0, g- + (-d/sigma - k) dt)          fire when max(g+, g-) >= h

    (g- alone when only a pitot reading low is tested: r = pitot - synthetic < 0.)
    sigma = sqrt(sigma_synthetic^2 + noise^2) [m/s]; k [sigma]; h [sigma s]. Weighting
    by dt makes h independent of the sample rate, and reads sigma^2 as the residual's
    variance per second: the noise is the larger of the healthy residual's RMS and its
    long-run sigma (``_lr_sigma_nb``), so a residual correlated over tens of seconds
    (gusts) does not accumulate like a drift. The baseline follows r with time constant
    ``baseline_tau_s`` only while both sums are below h/4, so a drift is not learnt
    away; over its first tau seconds it is the running mean."""
    if st[C_HAVE_BASELINE] == 0.0:
        st[C_BASELINE], st[C_HAVE_BASELINE], st[C_T] = residual, 1.0, t_s
        return 0.0
    dt = t_s - st[C_T]
    st[C_T] = t_s
    if not (0.0 < dt and dt < 1.0):
        return _pmax(st[C_G_POS], st[C_G_NEG])
    z = (residual - st[C_BASELINE]) / sigma
    k = cf[K_CUSUM_K]
    if cf[K_CUSUM_TWO_SIDED] != 0.0:
        st[C_G_POS] = _pmax(0.0, st[C_G_POS] + (z - k) * dt)
    st[C_G_NEG] = _pmax(0.0, st[C_G_NEG] + (-z - k) * dt)
    if learn and _pmax(st[C_G_POS], st[C_G_NEG]) < cf[K_CUSUM_H] / 4:
        st[C_LEARNT] += dt
        st[C_BASELINE] += dt / _pmin(st[C_LEARNT], cf[K_CUSUM_TAU]) * (residual
                                                                        - st[C_BASELINE])
    return _pmax(st[C_G_POS], st[C_G_NEG])


def _cusum_reset_nb(st):  # pragma: no cover - compiled
    """The CUSUM starts afresh: no baseline, both sums at zero."""
    st[C_HAVE_BASELINE] = 0.0
    st[C_G_POS] = 0.0
    st[C_G_NEG] = 0.0
    st[C_LEARNT] = 0.0


def glr_reset(st) -> None:
    """The ramp GLR starts afresh: an empty window, no baseline (compiled into the
    kernel; also what ``PitotMonitor`` calls when a latched fault clears)."""
    st[G_I0] = 0.0
    st[G_I1] = 0.0
    st[G_HAVE_LAST_T] = 0.0
    st[G_HAVE_BASELINE] = 0.0
    st[G_STATISTIC] = 0.0
    st[G_SLOPE] = 0.0
    st[G_ERROR] = 0.0
    st[G_ONSET] = 0.0
    st[G_NEXT_EVAL] = -math.inf


def _glr_update_nb(st, cf, buf, t_s, residual, sigma, freeze):  # pragma: no cover
    """The ramp GLR (glr.py) on one sample: append d = r - baseline to the window (the
    array grows or compacts in ``pitot_compiled.make_room``), trim it to ``window_s``,
    evaluate every ``eval_period_s`` (``glr.glr_evaluate``), and follow the baseline
    (time constant BASELINE_TAU_S) unless frozen: a slow fault is not absorbed. ``buf``
    has a free column (``_sample_nb`` sees to it)."""
    if st[G_HAVE_BASELINE] == 0.0:
        st[G_BASELINE], st[G_HAVE_BASELINE] = residual, 1.0
    have_prev = st[G_HAVE_LAST_T] != 0.0
    dt = t_s - st[G_LAST_T] if have_prev else 0.0
    if have_prev and not (0.0 < dt and dt < 1.0):
        _glr_reset(st)
        st[G_BASELINE], st[G_HAVE_BASELINE] = residual, 1.0
        dt = 0.0
    i = int(st[G_I1])
    buf[0, i] = t_s
    buf[1, i] = residual - st[G_BASELINE]
    buf[2, i] = dt
    i1 = i + 1
    st[G_I1] = i1
    st[G_LAST_T], st[G_HAVE_LAST_T] = t_s, 1.0
    lo = t_s - cf[K_GLR_WINDOW]
    i0 = int(st[G_I0])
    while i0 < i1 and buf[0, i0] < lo:
        i0 += 1
    st[G_I0] = i0
    if t_s >= st[G_NEXT_EVAL] - 1e-9:
        st[G_NEXT_EVAL] = t_s + cf[K_GLR_PERIOD]
        lam, slope, err, onset = _glr_evaluate(buf[0, i0:i1], buf[1, i0:i1], buf[2, i0:i1],
                                               cf[K_GLR_MIN_DURATION], sigma)
        st[G_STATISTIC], st[G_SLOPE], st[G_ERROR], st[G_ONSET] = lam, slope, err, onset
    if not freeze and dt > 0:
        a = _pmin(dt / cf[K_GLR_BASELINE_TAU], 1.0)
        st[G_BASELINE] += a * (residual - st[G_BASELINE])


def _rls_nb(st, cf, dt, y, a):  # pragma: no cover - compiled
    """Exponentially forgetting RLS on y = th0 + th1 a (forgetting exp(-dt/tau));
    r: the measurement noise of y relative to its size (the scale of theta)."""
    lam = math.exp(-dt / cf[K_LIFT_TAU_S])
    p00, p01, p11 = st[L_P00] / lam, st[L_P01] / lam, st[L_P11] / lam
    r = 1e-6
    ph0 = p00 + p01 * a
    ph1 = p01 + p11 * a
    s = ph0 + ph1 * a + r
    k0, k1 = ph0 / s, ph1 / s
    e = y - (st[L_TH0] + st[L_TH1] * a)
    st[L_TH0] += k0 * e
    st[L_TH1] += k1 * e
    st[L_P00] = p00 - k0 * ph0
    st[L_P01] = p01 - k0 * ph1
    st[L_P11] = p11 - k1 * ph1
    st[L_LEARNT_S] += dt


def _lift_reference_nb(st, cf, t_s, pitot, fz_in, alpha_rad, wingborne,
                       learn):  # pragma: no cover - compiled
    """The lift reference (lift.py, Wenz & Johansen Eq. 8) on one sample: V_lift in
    L_VLIFT and the gap V_lift - V_pitot [m/s] in L_GAP (L_HAVE_GAP 0.0: none here, not
    wing-borne, under ``min_load_g`` or not yet fitted); fits theta while ``learn``."""
    have_prev = st[L_HAVE_PREV_T] != 0.0
    dt = t_s - st[L_PREV_T] if have_prev else 0.0
    st[L_PREV_T], st[L_HAVE_PREV_T] = t_s, 1.0
    if not (0.0 < dt and dt < 1.0):
        st[L_LP_FZ + LP_PRIMED] = 0.0
        st[L_LP_V + LP_PRIMED] = 0.0
        st[L_LP_A + LP_PRIMED] = 0.0
        dt = 0.0
    fc, mf = cf[K_LIFT_LOWPASS_HZ], cf[K_MAX_FRACTION]
    fz = _lowpass(st, L_LP_FZ, fc, mf, fz_in, dt)
    v = _lowpass(st, L_LP_V, fc, mf, pitot, dt)
    a = _lowpass(st, L_LP_A, fc, mf, alpha_rad, dt)
    st[L_HAVE_GAP] = 0.0
    if not wingborne or -fz < cf[K_LIFT_MIN_FZ] or v < 1.0:
        return
    k = st[L_TH0] + st[L_TH1] * a
    if st[L_LEARNT_S] >= cf[K_LIFT_WARMUP_S] / 2 and k > 1e-5:
        st[L_VLIFT] = math.sqrt(-fz / k)
        st[L_GAP] = st[L_VLIFT] - v
        st[L_HAVE_GAP] = 1.0
    if learn and dt > 0.0:
        _rls(st, cf, dt, -fz / (v * v), a)
        if st[L_HAVE_GAP] != 0.0:
            gap = st[L_GAP]
            st[L_MS_N] += dt
            w = dt / _pmin(st[L_MS_N], cf[K_LIFT_RMS_TAU_S])
            st[L_MS] += w * (gap * gap - st[L_MS])


def _lift_update_nb(st, cf, t_s, pitot, fz, have_fz, hover, have_hover, alpha_deg,
                    learn):  # pragma: no cover - compiled
    """The lift reference's update: True when it ran (its gap, or
    None, then in L_GAP / L_HAVE_GAP); False: no reference, L_GAP left as it was."""
    if cf[K_LIFT_ENABLED] == 0.0 or not have_fz:
        return False
    wingborne = not have_hover or hover <= cf[K_LIFT_MAX_HOVER_RPM]
    _lift_reference(st, cf, t_s, pitot, fz, alpha_deg * cf[K_DEG2RAD], wingborne, learn)
    return True


def _lift_test_nb(st, cf, t_s, pitot, rf, faulty, noise_known, converging, fz, have_fz,
                  hover, have_hover, alpha_deg):  # pragma: no cover - compiled
    """The ``lift`` criterion (LiftSection): both references say the pitot is low.
    Whether it fires; its event's numbers in the E_LIFT_ slots (and L_GAP) when it does.

    Its residual baseline (the estimator's slow bias, time constant
    LIFT_BASELINE_TAU_S) and the lift fit hold still while a drop builds up, so a
    fault is not absorbed into them, but for LIFT_HOLD_S at most: this test is for
    fast faults, and a hold that never ends would make its own drop. The drop's
    threshold is ``k_sigma`` times the healthy RMS of the drop itself (residual
    minus this baseline), learnt on the samples the lift fit learns from."""
    have_t = st[M_HAVE_LIFT_T] != 0.0
    dt = t_s - st[M_LIFT_T] if have_t else 0.0
    st[M_LIFT_T], st[M_HAVE_LIFT_T] = t_s, 1.0
    if st[M_HAVE_LIFT_BASE] == 0.0 or not (0.0 < dt and dt < 1.0):
        st[M_LIFT_BASE], st[M_HAVE_LIFT_BASE] = rf, 1.0
    dev = rf - st[M_LIFT_BASE]
    building = st[M_LIFT_C] >= 0.5
    if building:
        st[M_LIFT_HOLD_S] += dt
    else:
        st[M_LIFT_HOLD_S] = 0.0
    hold = building and st[M_LIFT_HOLD_S] < cf[K_LIFT_HOLD_S]
    if not hold and not faulty:
        st[M_LIFT_BASE] += _pmin(dt / cf[K_LIFT_BASELINE_TAU_S], 1.0) * (rf - st[M_LIFT_BASE])
    learn = not faulty and not hold and abs(dev) < cf[K_LOW_THRESHOLD]
    if learn and 0.0 < dt and dt < 1.0:
        st[M_LIFT_DEV_N] += dt
        w = dt / _pmin(st[M_LIFT_DEV_N], cf[K_DEV_RMS_TAU_S])
        st[M_LIFT_DEV_MS] += w * (dev * dev - st[M_LIFT_DEV_MS])
    have_gap = (_lift_update(st, cf, t_s, pitot, fz, have_fz, hover, have_hover,
                             alpha_deg, learn) and st[L_HAVE_GAP] != 0.0)
    gap = st[L_GAP]
    have_rms = st[L_MS_N] >= cf[K_LIFT_WARMUP_S] / 2
    gap_rms = math.sqrt(st[L_MS]) if have_rms else 0.0
    if (not have_gap or not have_rms or gap_rms > cf[K_LIFT_MAX_RMS]
            or not noise_known or st[M_LIFT_DEV_N] < cf[K_DEV_RMS_WARMUP_S]
            or converging):
        st[M_LIFT_C] = 0.0
        st[M_LIFT_OFFERED] = 0.0
        _persist(st, P_LIFT, t_s, False, cf[K_LIFT_TIME])
        return False
    st[M_LIFT_OFFERED] = 1.0
    # each reference on its own: the pitot below the synthetic airspeed by z_dev (a
    # gust does that too) and below the lift-implied airspeed by z_gap (a gust does
    # not: the wing sees it). A fault is the one thing that does both. Each threshold
    # is k_sigma times the healthy RMS of the quantity it is compared with: dev is
    # taken around a 10 s baseline, so its spread is that of the residual around a 10 s
    # mean, not _dev_rms (around the CUSUM's 60 s baseline, which also holds the 10-60 s
    # wander that the 10 s baseline takes out: 0.93 against 1.20 m/s at 105 s of the
    # real flight).
    dev_rms = math.sqrt(st[M_LIFT_DEV_MS])
    z_dev = _pmax(cf[K_LIFT_MIN_MPS], cf[K_LIFT_K_SIGMA] * dev_rms)
    z_gap = _pmax(cf[K_LIFT_MIN_MPS], cf[K_LIFT_K_SIGMA] * gap_rms)
    c = _pmin(-dev / z_dev, gap / z_gap)
    st[M_LIFT_C] = c
    hit = _persist(st, P_LIFT, t_s, c >= 1.0, cf[K_LIFT_TIME])
    if hit:
        st[E_LIFT_GAP_RMS] = gap_rms
        st[E_LIFT_SCORE] = c
        st[E_LIFT_GAP_THRESHOLD] = z_gap
        st[E_LIFT_DROP] = -dev
        st[E_LIFT_DEV_THRESHOLD] = z_dev
        st[E_LIFT_DEV_RMS] = dev_rms
    return hit


def _suspension_nb(cf, pitot, airspeed, sigma, alpha_deg, beta_deg,
                   judgeable):  # pragma: no cover - compiled
    """Why no verdict is possible, as a reason code (NO_REASON: verdicts possible): the
    estimate not judgeable, its sigma too high, too slow for a pitot, flow angles
    outside the pitot's range."""
    if not judgeable:
        return NOT_JUDGEABLE
    if sigma > cf[K_MAX_SIGMA]:
        return SIGMA_HIGH
    if _pmax(pitot, airspeed) < cf[K_MIN_AIRSPEED]:
        return TOO_SLOW
    if abs(alpha_deg) > cf[K_MAX_FLOW_ANGLE] or abs(beta_deg) > cf[K_MAX_FLOW_ANGLE]:
        return FLOW_ANGLE
    return NO_REASON


def _dev_rms_nb(st, cf):  # pragma: no cover - compiled
    """RMS of the healthy filtered residual around its baseline [m/s], once known."""
    return math.sqrt(st[M_DEV_MS]) if st[M_DEV_N] >= cf[K_DEV_RMS_WARMUP_S] else 0.0


def _lr_sigma_nb(st, cf):  # pragma: no cover - compiled
    """Long-run sigma of the healthy residual around its baseline [m/s], once known.

    The CUSUM and GLR weight each sample by its interval, so they read sigma^2 as the
    residual's variance per second (its spectral density at zero frequency, glr.py): a
    white residual of that density has the statistics' healthy distribution. A residual
    correlated over T seconds has the density 2 T s^2 (s its RMS), not s^2: with gusts
    correlated over tens of seconds its sums grow like a drift. The density is measured
    as 2 tau Var(low-pass_tau(residual)) (LR_TAU_S)."""
    if st[M_LR_M] < cf[K_DEV_RMS_WARMUP_S]:
        return 0.0
    return math.sqrt(2.0 * cf[K_LR_TAU_S] * st[M_LR_MS])


# ---------------------------------------------------------------- the sample
def _sample_core_nb(st, cf, buf, ds, dc, t_s, pitot, have_syn, airspeed, sigma, alpha_deg,
                    beta_deg, converging, judgeable, fz, have_fz, hover,
                    have_hover, course_deg):  # pragma: no cover - compiled
    """``PitotMonitor.sample`` up to the events: ``(event << EVENT_SHIFT) | reason``."""
    stuck = False
    have_prev_reading = st[M_HAVE_LAST_READING] != 0.0
    prev_reading = st[M_LAST_READING]
    if have_prev_reading:
        same = abs(pitot - prev_reading) <= cf[K_STUCK_TOL]
        flying = have_syn and airspeed >= cf[K_MIN_AIRSPEED]
        stuck = _persist(st, P_STUCK, t_s, same and flying, cf[K_STUCK_TIME])
    st[M_LAST_READING], st[M_HAVE_LAST_READING] = pitot, 1.0
    if not have_syn:
        return NO_ESTIMATE
    r = pitot - airspeed
    have_prev_syn = st[M_HAVE_PREV_SYN] != 0.0
    prev_syn = st[M_PREV_SYN]
    st[M_PREV_SYN], st[M_HAVE_PREV_SYN] = airspeed, 1.0
    rf = _signal_update(st, cf, t_s, r)
    drf = st[R_DERIVATIVE]
    reason = _suspension(cf, pitot, airspeed, sigma, alpha_deg, beta_deg, judgeable)
    faulty = st[M_FAULTY] != 0.0
    # residual noise: the configured floor, what this flight's healthy residual shows
    # around its baseline, or its long-run sigma (gusts correlated over tens of seconds:
    # the CUSUM and GLR sums treat the normalised residual as white)
    noise = _pmax(_pmax(cf[K_GLR_NOISE], _dev_rms(st, cf)), _lr_sigma(st, cf))
    sigma_total = math.sqrt(sigma ** cf[K_TWO] + noise ** cf[K_TWO])
    freeze = (reason != NO_REASON or faulty
              or st[G_STATISTIC] > cf[K_GLR_THRESHOLD] / 3)
    _glr_update(st, cf, buf, t_s, rf, sigma_total, freeze)
    g_stat, g_slope, g_err, g_onset = (st[G_STATISTIC], st[G_SLOPE], st[G_ERROR],
                                       st[G_ONSET])
    cs = _cusum_update(st, cf, t_s, r, sigma_total, reason == NO_REASON and not faulty)
    dt_prev = t_s - st[M_PREV_T] if st[M_HAVE_PREV_T] != 0.0 else 0.0
    if reason != NO_REASON and not faulty:
        _lift_update(st, cf, t_s, pitot, fz, have_fz, hover, have_hover, alpha_deg, False)
        for o in (P_LIFT, P_HIGH, P_LOW, P_DER):
            st[o + PS_HAVE_SINCE] = 0.0
        _glr_reset(st)
        _cusum_reset(st)
        _drift_step(ds, dc, t_s, rf, False, False, False, 0.0)
        if airspeed >= cf[K_MIN_AIRSPEED]:
            _learn_noise(st, cf, dt_prev)
        st[M_PREV_T], st[M_HAVE_PREV_T] = t_s, 1.0
        return reason
    # Gusts: an estimator that cannot follow them (GNSS and inertia only) leaves the
    # along-flow gust in the residual; where this flight's healthy residual is rougher
    # than the paper's conditions, the magnitude thresholds rise with it.
    dev_rms = _dev_rms(st, cf)
    noise_known = st[M_DEV_N] >= cf[K_DEV_RMS_WARMUP_S]
    z_high = _pmax(_pmax(cf[K_HIGH_THRESHOLD], cf[K_SIGMA_GAIN] * sigma),
                   cf[K_HIGH_NOISE_GAIN] * dev_rms)
    z_low = _pmax(_pmax(cf[K_LOW_THRESHOLD], cf[K_SIGMA_GAIN] * sigma),
                  cf[K_LOW_NOISE_GAIN] * dev_rms)
    hit_high = cf[K_HIGH_ENABLED] != 0.0 and _persist(st, P_HIGH, t_s, abs(rf) >= z_high,
                                                      cf[K_HIGH_TIME])
    z_der = _pmax(cf[K_DER_THRESHOLD], cf[K_NOISE_GAIN] * math.sqrt(st[R_MS]))
    der = abs(drf) >= z_der and st[R_LEARNT_S] >= cf[K_NOISE_WARMUP_S]
    if der and st[P_DER + PS_HAVE_SINCE] == 0.0:  # it starts: the readings before it
        st[M_DER_P0] = prev_reading if have_prev_reading else pitot
        st[M_DER_S0] = prev_syn if have_prev_syn else airspeed
    # the derivative criterion's isolation: since the condition started, the pitot
    # reading must have moved at least as far as the synthetic airspeed (paper Table 4's
    # logic: a failed sensor disturbs its own signal). A blocked tube moves the reading
    # by 10-20 m/s and leaves the estimate; a force model that is wrong for a moment
    # moves the estimate and leaves the pitot: on the simulated VSQP's back-transition
    # (vsqp-transition seed 3, 3516 s) the hover rotors spinning up stepped the
    # force-model estimate 16.7 -> 18.4 -> 13.0 m/s in 0.4 s, the pitot moving 1 m/s, and
    # the residual's rate passed 37 m/s^2 (threshold 27): a pitot alarm on a healthy pitot.
    hit_der = (cf[K_DER_ENABLED] != 0.0 and _persist(st, P_DER, t_s, der, cf[K_DER_TIME])
               and abs(pitot - st[M_DER_P0]) >= abs(airspeed - st[M_DER_S0]))
    hit_low = (cf[K_LOW_ENABLED] != 0.0 and not converging
               and _persist(st, P_LOW, t_s, abs(rf) >= z_low, cf[K_LOW_TIME]))
    # Gusts: where the residual is rougher than the conditions the paper's 25 m/s^2
    # derivative threshold was set for (its learnt floor is higher), gusts also make
    # ramps; the ramp test's threshold rises by the same ratio (no false alarms in strong
    # turbulence, peers.md), and is the configured one in calm air.
    h_glr = cf[K_GLR_THRESHOLD] * _pmax(1.0, z_der / cf[K_DER_THRESHOLD])
    # the ramp must also be visible in the residual now: same sign, large enough
    dev = rf - (st[G_BASELINE] if st[G_HAVE_BASELINE] != 0.0 else rf)
    hit_glr = (
        cf[K_GLR_ENABLED] != 0.0 and not converging and noise_known and g_stat >= h_glr
        and abs(g_slope) >= cf[K_GLR_MIN_RATE] and abs(g_err) >= cf[K_GLR_MIN_ERROR]
        and dev * g_slope > 0 and abs(dev) >= cf[K_GLR_MIN_ERROR]
        and (cf[K_GLR_BOTH] != 0.0 or g_slope < 0)
    )
    hit_cusum = (cf[K_CUSUM_ENABLED] != 0.0 and not converging and noise_known
                 and cs >= cf[K_CUSUM_H])
    hit_lift = _lift_test(st, cf, t_s, pitot, rf, faulty, noise_known, converging, fz,
                          have_fz, hover, have_hover, alpha_deg)
    # the dead criterion (DeadSection) on this sample: a reading near zero that both
    # references, the synthetic airspeed and the lift-implied one, put at least z_high
    # (the high criterion's threshold) below them. The lift reference must have been
    # offered at this sample (fitted, quiet, the filter converged), so this runs only in
    # wing-borne flight (M_LIFT_OFFERED implies L_HAVE_GAP, so L_VLIFT is current).
    hit_dead = (cf[K_DEAD_ENABLED] != 0.0 and st[M_LIFT_OFFERED] != 0.0
                and st[L_HAVE_GAP] != 0.0 and pitot <= cf[K_DEAD_MAX_READING]
                and airspeed - pitot >= z_high and st[L_VLIFT] - pitot >= z_high)
    # the drift criterion (drift.py) with the lift reference where it is quiet enough
    lift_ok = (st[L_HAVE_GAP] != 0.0 and st[L_MS_N] >= cf[K_LIFT_WARMUP_S] / 2
               and math.sqrt(st[L_MS]) <= dc[DC_LIFT_MAX_RMS])
    judged = reason == NO_REASON and course_deg >= dc[DC_MIN_COURSE]
    hit_drift = _drift_step(ds, dc, t_s, rf, judged, not faulty, lift_ok,
                            st[L_GAP] if lift_ok else 0.0)
    if not faulty and not hit_der and not hit_high and not hit_dead:
        _learn_noise(st, cf, dt_prev)
        # learnt while the CUSUM's sum is below a quarter of its threshold, as its
        # baseline is: a slow fault is not learnt away. (Gating on the GLR statistic,
        # normalised by this very RMS, excluded the largest healthy excursions of a
        # correlated residual and biased it low: 0.49 m/s on quadplane-mission seed 2,
        # whose residual's standard deviation is 1.0 m/s.)
        if (st[C_HAVE_BASELINE] != 0.0 and 0 < dt_prev and dt_prev < 1.0
                and cs < cf[K_CUSUM_H] / 4):
            d = rf - st[C_BASELINE]
            st[M_DEV_N] += dt_prev
            st[M_DEV_MS] += dt_prev / _pmin(st[M_DEV_N], cf[K_DEV_RMS_TAU_S]) * (
                d * d - st[M_DEV_MS])
            st[M_LR_N] += dt_prev
            st[M_LR_Y] += _pmin(dt_prev / cf[K_LR_TAU_S], 1.0) * (d - st[M_LR_Y])
            if st[M_LR_N] >= cf[K_LR_TAU_S]:
                st[M_LR_M] += dt_prev
                st[M_LR_MS] += dt_prev / _pmin(st[M_LR_M], cf[K_DEV_RMS_TAU_S]) * (
                    st[M_LR_Y] * st[M_LR_Y] - st[M_LR_MS])
    st[M_PREV_T], st[M_HAVE_PREV_T] = t_s, 1.0
    st[E_RF], st[E_DRF], st[E_Z_DER] = rf, drf, z_der
    if not faulty:
        if hit_dead:
            ev, held = EV_DEAD, 0.0
            st[E_DEAD_MARGIN] = z_high
        elif hit_der:
            ev, held = EV_DERIVATIVE, _held(st, P_DER)
        elif hit_high:
            ev, held = EV_HIGH, _held(st, P_HIGH)
        elif hit_lift:
            ev, held = EV_LIFT, _held(st, P_LIFT)
        elif hit_glr:
            ev, held = EV_GLR, -g_onset
            st[E_GLR_THRESHOLD] = h_glr
        elif hit_drift:
            ev, held = EV_DRIFT, ds[DS_HELD]
            ds[DS_LATCHED] = 1.0
        elif hit_low:
            ev, held = EV_LOW, _held(st, P_LOW)
        elif hit_cusum:
            ev, held = EV_CUSUM, 0.0
            st[E_CUSUM] = cs
        elif stuck:
            ev, held = EV_STUCK, _held(st, P_STUCK)
        else:
            return reason
        st[E_HELD] = held
        return (ev << EVENT_SHIFT) | reason
    # latched: healthy again when the filtered residual is back near the estimator's
    # own bias and steady
    base = st[C_BASELINE] if st[C_HAVE_BASELINE] != 0.0 and st[C_BASELINE] != 0.0 else 0.0
    # Healthy is judged on the residual's low-pass (recovery_lowpass_s), restarted at
    # every sample beyond the high threshold so that it holds the healthy readings, not
    # the fault's level: a noisy but healthy pitot (the SITL plane's passes the low
    # threshold in 5-10 % of its samples) would otherwise restart the period at every
    # excursion (a 5 s fault stayed latched 60 s). Toward the side the fault read, the
    # bound is half the residual at detection, at least recovery_k_sigma healthy RMS
    # (the configured noise until that is learnt), at most the low threshold: a drift
    # the lift test caught at 1.9 m/s is not healthy while it grows, while after a
    # 10-20 m/s drop a gust may move the healthy residual a few m/s that way. Away from
    # it the bound is the low threshold: the estimator's bias wanders while the
    # baseline is frozen (SITL plane: 2.3 m/s in the 12 s of a ramp fault). A fault the
    # drift criterion latched also waits for it (drift.drift_settled).
    d0 = st[M_REC_D0]
    side = 1.0 if d0 > 0.0 else -1.0 if d0 < 0.0 else 0.0
    rec_noise = dev_rms if noise_known else cf[K_GLR_NOISE]
    rec_bound = _pmin(z_low, _pmax(0.5 * abs(d0), cf[K_RECOVERY_K_SIGMA] * rec_noise))
    d = rf - base
    if st[M_HAVE_REC_Y] == 0.0 or not (0.0 < dt_prev and dt_prev < 1.0) or abs(d) >= z_high:
        st[M_REC_Y], st[M_HAVE_REC_Y] = d, 1.0
    else:
        st[M_REC_Y] += _pmin(dt_prev / cf[K_RECOVERY_LOWPASS_S], 1.0) * (d - st[M_REC_Y])
    y = st[M_REC_Y]
    toward = side * y if side != 0.0 else abs(y)
    healthy = (toward < rec_bound and -side * y < z_low and abs(d) < z_high
               and abs(drf) < z_der and not stuck and reason == NO_REASON
               and _drift_settled(ds, dc))
    if _persist(st, P_HEALTHY, t_s, healthy, cf[K_RECOVERY_S]):
        return (EV_CLEARED << EVENT_SHIFT) | reason
    return reason


def _sample_nb(st, cf, buf, ds, dc, t_s, pitot, have_syn, airspeed, sigma, alpha_deg,
               beta_deg, converging, judgeable, fz, have_fz, hover, have_hover,
               course_deg):  # pragma: no cover
    """One pitot sample (the flags are 0.0/1.0): ``(event << EVENT_SHIFT) | reason``;
    NEED_ROOM, or BAD_CUTOFF when a low-pass could not be designed."""
    if st[G_I1] >= buf.shape[1]:  # numba does not check bounds: never write past it
        return NEED_ROOM
    code = _sample_core(st, cf, buf, ds, dc, t_s, pitot, have_syn != 0.0, airspeed, sigma,
                        alpha_deg, beta_deg, converging != 0.0, judgeable != 0.0, fz,
                        have_fz != 0.0, hover, have_hover != 0.0, course_deg)
    if st[M_BAD_CUTOFF] != 0.0:
        return BAD_CUTOFF
    return code


# ---------------------------------------------------------------- the one source, run
#: the kernel's own helpers, by the names its functions call them (each is the
#: ``_nb`` function of that name; ``_glr_reset`` is ``glr_reset``)
_LOCAL = ("_pmax", "_pmin", "_persist", "_held", "_lowpass", "_signal_update",
          "_learn_noise", "_cusum_update", "_cusum_reset", "_glr_update", "_rls",
          "_lift_reference", "_lift_update", "_lift_test", "_suspension", "_dev_rms",
          "_lr_sigma", "_sample_core")


def _glr_evaluate_lists(t_abs, d, w, min_duration_s, sigma):
    """``glr.glr_evaluate`` on the window as lists: plain Python reads a list element
    several times faster than an array's."""
    return glr_evaluate(t_abs.tolist(), d.tolist(), w.tolist(), min_duration_s, sigma)


def _plain_kernel():
    """``_sample_nb`` as plain Python calling plain helpers, in a namespace of its own
    (whatever this module binds for numba): what runs where numba cannot."""
    ns = dict(globals())
    for name in _LOCAL:
        ns[name] = types.FunctionType(ns[name + "_nb"].__code__, ns, name)
    ns["_glr_reset"] = types.FunctionType(glr_reset.__code__, ns, "glr_reset")
    ns.update(_adaptive_lowpass=adaptive_lowpass, _glr_evaluate=_glr_evaluate_lists,
              _persist_slots=persist, _held_slots=held, _sig_update=signal_update,
              _sig_learn=signal_learn,
              _drift_step=drift_step, _drift_settled=drift_settled)
    return types.FunctionType(_sample_nb.__code__, ns, "_sample_nb")


plain_sample_kernel = _plain_kernel()
#: the lift reference alone, plain (pitot_compiled.lift_reference)
plain_lift_reference = plain_sample_kernel.__globals__["_lift_reference"]

if HAVE_NUMBA:
    _pmax = njit(cache=True, nogil=True)(_pmax_nb)
    _pmin = njit(cache=True, nogil=True)(_pmin_nb)
    _persist = njit(cache=True, nogil=True)(_persist_nb)
    _held = njit(cache=True, nogil=True)(_held_nb)
    _lowpass = njit(cache=True, nogil=True)(_lowpass_nb)
    _signal_update = njit(cache=True, nogil=True)(_signal_update_nb)
    _learn_noise = njit(cache=True, nogil=True)(_learn_noise_nb)
    _cusum_update = njit(cache=True, nogil=True)(_cusum_update_nb)
    _cusum_reset = njit(cache=True, nogil=True)(_cusum_reset_nb)
    _glr_update = njit(cache=True, nogil=True)(_glr_update_nb)
    _rls = njit(cache=True, nogil=True)(_rls_nb)
    _lift_reference = njit(cache=True, nogil=True)(_lift_reference_nb)
    _lift_update = njit(cache=True, nogil=True)(_lift_update_nb)
    _lift_test = njit(cache=True, nogil=True)(_lift_test_nb)
    _suspension = njit(cache=True, nogil=True)(_suspension_nb)
    _dev_rms = njit(cache=True, nogil=True)(_dev_rms_nb)
    _lr_sigma = njit(cache=True, nogil=True)(_lr_sigma_nb)
    _sample_core = njit(cache=True, nogil=True)(_sample_core_nb)
    _glr_reset = njit(cache=True, nogil=True)(glr_reset)
    _glr_evaluate = njit(cache=True, nogil=True)(glr_evaluate)
    _adaptive_lowpass = adaptive_lowpass_compiled
    _persist_slots = persist_compiled
    _held_slots = held_compiled
    _sig_update = signal_update_compiled
    _sig_learn = signal_learn_compiled
    _drift_step = drift_step_compiled
    _drift_settled = drift_settled_compiled
    sample_kernel = njit(cache=True, nogil=True)(_sample_nb)
else:  # pragma: no cover - depends on the environment
    sample_kernel = plain_sample_kernel
