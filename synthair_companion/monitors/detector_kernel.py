"""``InnovationDetector.update`` as one compiled call (numba).

A detector update is a low-pass (``ScalarButter2`` with its learnt rate), a finite
difference, two running RMS values and three persistence criteria: some forty
attribute reads and writes across five objects, which in Python cost more than the
filter step's algebra. Each detector runs once per filter step and axis (and once
per GNSS fix), so this kernel keeps the same state in one float array and does the
same operations in the same order (``FilteredSignal.update``, ``learn_noise``,
``Persistence.update``, ``butter2_coefficients``); ``sensors.InnovationDetector``
uses it when numba is installed and the object implementation otherwise, with the
same numbers (``tests/acceptance/test_compiled_paths.py``).

A ``None`` of the object implementation is a 0.0 in the slot's ``HAVE_`` flag.
"""

from __future__ import annotations

import math

from synthair_companion.compiled import HAVE_NUMBA, njit
from synthair_companion.core.butterworth import (
    LP_A1,
    LP_A2,
    LP_B0,
    LP_B1,
    LP_B2,
    LP_DT,
    LP_HAVE_DT,
    LP_HAVE_RATE,
    LP_PRIMED,
    LP_RATE,
    LP_SIZE,
    LP_Z1,
    LP_Z2,
)
from synthair_companion.core.butterworth import adaptive_lowpass_compiled as _adaptive_lowpass

# State layout (one float array): FilteredSignal, its ScalarButter2 (learnt rate,
# coefficients b0 b1 b2 a1 a2, state), the Persistence of the derivative, magnitude
# and healthy criteria (since, last time), the detector's previous update time.
# numba reads module constants, not dict entries: hence one name per slot.
S_VALUE = 0
S_DERIVATIVE = 1
S_PREV = 2
S_HAVE_PREV = 3
S_PREV_T = 4
S_HAVE_PREV_T = 5
S_MS = 6
S_VS = 7
S_N = 8
S_LEARNT_S = 9
# the low-pass's block (butterworth.adaptive_lowpass), slots 10-21
LP_BLOCK = 10
S_LP_DT = LP_BLOCK + LP_DT
S_HAVE_LP_DT = LP_BLOCK + LP_HAVE_DT
S_RATE_HZ = LP_BLOCK + LP_RATE
S_HAVE_RATE_HZ = LP_BLOCK + LP_HAVE_RATE
S_B0 = LP_BLOCK + LP_B0
S_B1 = LP_BLOCK + LP_B1
S_B2 = LP_BLOCK + LP_B2
S_A1 = LP_BLOCK + LP_A1
S_A2 = LP_BLOCK + LP_A2
S_Z1 = LP_BLOCK + LP_Z1
S_Z2 = LP_BLOCK + LP_Z2
S_PRIMED = LP_BLOCK + LP_PRIMED
S_DER_SINCE = LP_BLOCK + LP_SIZE
S_HAVE_DER_SINCE = 23
S_DER_LAST = 24
S_HAVE_DER_LAST = 25
S_HIGH_SINCE = 26
S_HAVE_HIGH_SINCE = 27
S_HIGH_LAST = 28
S_HAVE_HIGH_LAST = 29
S_OK_SINCE = 30
S_HAVE_OK_SINCE = 31
S_OK_LAST = 32
S_HAVE_OK_LAST = 33
S_T = 34
S_HAVE_T = 35
N_STATE = 36
# Configuration layout (one float array).
C_CUTOFF_HZ = 0
C_MAX_FRACTION = 1
C_NOISE_GAIN = 2
C_HIGH_THRESHOLD = 3
C_HIGH_TIME_S = 4
C_HIGH_ENABLED = 5
C_DER_THRESHOLD = 6
C_DER_TIME_S = 7
C_DER_ENABLED = 8
C_RECOVERY_S = 9
C_RMS_TAU_S = 10
C_WARMUP_S = 11
N_CONFIG = 12
#: name -> index, for Python callers
STATE = {name[2:].lower(): i for name, i in globals().items() if name.startswith("S_")}
CONFIG = {name[2:].lower(): i for name, i in globals().items() if name.startswith("C_")}
#: ``update`` results: the criterion that fired (code // 2) and healthy (code % 2).
FIRED_NONE, FIRED_DERIVATIVE, FIRED_HIGH = 0, 1, 2
#: ``update`` result when the low-pass cannot be designed (the object path raises).
BAD_CUTOFF = -1



def _persist_nb(st, since, last, t_s, condition, time_s):  # pragma: no cover - compiled
    """``Persistence.update``; ``since``/``last``: the slots of its two times."""
    have_prev = st[last + 1] != 0.0
    prev = st[last]
    st[last] = t_s
    st[last + 1] = 1.0
    if not condition:
        st[since + 1] = 0.0
        return False
    if st[since + 1] == 0.0:
        st[since] = prev if have_prev and t_s - prev < 1.0 else t_s
        st[since + 1] = 1.0
    return t_s - st[since] >= time_s - 1e-9


def _lowpass_nb(st, cfg, x, dt):  # pragma: no cover - compiled
    """``ScalarButter2.__call__`` on the block at LP_BLOCK (butterworth.adaptive_lowpass):
    (output, True), or (NaN, False) for a cutoff the filter cannot have (the object path
    raises)."""
    return _adaptive_lowpass(st, LP_BLOCK, cfg[C_CUTOFF_HZ], cfg[C_MAX_FRACTION], x, dt)


def _update_nb(st, cfg, t_s, x, floor, rate_floor):  # pragma: no cover - compiled
    """``InnovationDetector.update``: ``2 * fired + healthy`` (see FIRED_*)."""
    # FilteredSignal.update
    have_prev_t = st[S_HAVE_PREV_T] != 0.0
    dt = t_s - st[S_PREV_T] if have_prev_t else 0.0
    if have_prev_t and not 0 < dt < 1.0:
        st[S_PRIMED] = 0.0  # FilteredSignal.reset
        st[S_HAVE_PREV] = 0.0
        st[S_HAVE_PREV_T] = 0.0
        st[S_DERIVATIVE] = 0.0
        dt = 0.0
    y, designed = _lowpass(st, cfg, x, dt)
    if not designed:
        return BAD_CUTOFF
    if st[S_HAVE_PREV] != 0.0 and dt > 0:
        st[S_DERIVATIVE] = (y - st[S_PREV]) / dt
    else:
        st[S_DERIVATIVE] = 0.0
    st[S_PREV], st[S_HAVE_PREV] = y, 1.0
    st[S_PREV_T], st[S_HAVE_PREV_T] = t_s, 1.0
    st[S_VALUE] = y
    dy = st[S_DERIVATIVE]
    known = st[S_LEARNT_S] >= cfg[C_WARMUP_S]
    value_rms = math.sqrt(st[S_VS]) if known else 0.0
    derivative_rms = math.sqrt(st[S_MS])
    gain = cfg[C_NOISE_GAIN]
    # max(threshold, floor, gain * rms), as Python's max: the first of the largest
    z = cfg[C_HIGH_THRESHOLD]
    if floor > z:
        z = floor
    if gain * value_rms > z:
        z = gain * value_rms
    zd = cfg[C_DER_THRESHOLD]
    if gain * derivative_rms > zd:
        zd = gain * derivative_rms
    if rate_floor > zd:
        zd = rate_floor
    fired = FIRED_NONE
    if cfg[C_DER_ENABLED] != 0.0 and _persist(
            st, S_DER_SINCE, S_DER_LAST, t_s, abs(dy) >= zd and known,
            cfg[C_DER_TIME_S]):
        fired = FIRED_DERIVATIVE
    if cfg[C_HIGH_ENABLED] != 0.0 and _persist(
            st, S_HIGH_SINCE, S_HIGH_LAST, t_s, abs(y) >= z, cfg[C_HIGH_TIME_S]):
        if fired == FIRED_NONE:
            fired = FIRED_HIGH
    quiet = abs(y) < z / 2 and abs(dy) < zd / 2
    healthy = _persist(st, S_OK_SINCE, S_OK_LAST, t_s, quiet, cfg[C_RECOVERY_S])
    if fired == FIRED_NONE and st[S_HAVE_T] != 0.0:
        # FilteredSignal.learn_noise(t_s - t)
        ldt = t_s - st[S_T]
        if 0 < ldt < 1.0:
            st[S_N] += 1.0
            st[S_LEARNT_S] += ldt
            a = ldt / cfg[C_RMS_TAU_S]
            if 1.0 < a:  # max(min(ldt / tau, 1.0), 1.0 / n)
                a = 1.0
            if 1.0 / st[S_N] > a:
                a = 1.0 / st[S_N]
            d = st[S_DERIVATIVE]
            v = st[S_VALUE]
            st[S_MS] += a * (d * d - st[S_MS])
            st[S_VS] += a * (v * v - st[S_VS])
    st[S_T], st[S_HAVE_T] = t_s, 1.0
    return 2 * fired + (1 if healthy else 0)


if HAVE_NUMBA:
    _persist = njit(cache=True, nogil=True)(_persist_nb)
    _lowpass = njit(cache=True, nogil=True)(_lowpass_nb)
    update_kernel = njit(cache=True, nogil=True)(_update_nb)
else:  # pragma: no cover - depends on the environment
    update_kernel = None
