"""The innovation detector's update (``sensors.InnovationDetector.update``): one source,
compiled by numba where it can run (``compiled.jit_together``), run as plain Python
where it cannot.

A detector update is a filtered signal (criteria.signal_update: the low-pass with its
learnt rate, the finite difference, the healthy RMS of both) and three persistence
criteria (criteria.persist) on one float array. Each detector runs once per filter
step and axis (and once per GNSS fix). ``update`` is the plain function,
``update_kernel`` what the detectors call (tests/acceptance/test_compiled_paths.py
holds the two equal).
"""

from __future__ import annotations

import math

from synthair_companion.compiled import jit_together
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
from synthair_companion.monitors.criteria import persist, signal_learn, signal_update

# State layout (one float array): the filtered signal (criteria.SIG_*, its low-pass
# block from slot 10), the persistence of the derivative, magnitude and healthy
# criteria (since, last time, each with its HAVE_ flag), the previous update time.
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
C_NOISE_CEILING = 12
C_QUIET_LEARN = 13
N_CONFIG = 14
#: name -> index, for Python callers
STATE = {name[2:].lower(): i for name, i in globals().items() if name.startswith("S_")}
CONFIG = {name[2:].lower(): i for name, i in globals().items() if name.startswith("C_")}
#: ``update`` results: the criterion that fired (code // 2) and healthy (code % 2).
FIRED_NONE, FIRED_DERIVATIVE, FIRED_HIGH = 0, 1, 2
#: ``update`` result when the low-pass cannot be designed (the detector raises).
BAD_CUTOFF = -1


def update(st, cfg, t_s, x, floor, rate_floor):
    """One innovation ``x`` at ``t_s``: ``2 * fired + healthy`` (see FIRED_*), or
    BAD_CUTOFF. |x_f| >= Z for T, or |dx_f/dt| >= Z' for T' (Table 3), with
    Z = max(threshold, floor, min(gain * value RMS, ceiling * threshold)) and
    Z' = max(threshold, min(gain * derivative RMS, ceiling * threshold), rate_floor);
    healthy again when both are below half their thresholds for ``recovery_s``. The
    noise is learnt while nothing fires, or with ``quiet_learn`` only while both are
    below half their thresholds (a fault that builds up slowly would otherwise be
    learnt as noise and raise Z ahead of itself); the ceiling bounds what noise can do
    to a threshold."""
    y, designed = signal_update(st, 0, cfg[C_CUTOFF_HZ], cfg[C_MAX_FRACTION], t_s, x)
    if not designed:
        return BAD_CUTOFF
    dy = st[S_DERIVATIVE]
    known = st[S_LEARNT_S] >= cfg[C_WARMUP_S]
    value_rms = math.sqrt(st[S_VS]) if known else 0.0
    derivative_rms = math.sqrt(st[S_MS])
    gain = cfg[C_NOISE_GAIN]
    # max(threshold, floor, gain * rms), as Python's max: the first of the largest
    z = cfg[C_HIGH_THRESHOLD]
    z_noise = gain * value_rms
    if z_noise > cfg[C_NOISE_CEILING] * cfg[C_HIGH_THRESHOLD]:
        z_noise = cfg[C_NOISE_CEILING] * cfg[C_HIGH_THRESHOLD]
    if floor > z:
        z = floor
    if z_noise > z:
        z = z_noise
    zd = cfg[C_DER_THRESHOLD]
    zd_noise = gain * derivative_rms
    if zd_noise > cfg[C_NOISE_CEILING] * cfg[C_DER_THRESHOLD]:
        zd_noise = cfg[C_NOISE_CEILING] * cfg[C_DER_THRESHOLD]
    if zd_noise > zd:
        zd = zd_noise
    if rate_floor > zd:
        zd = rate_floor
    fired = FIRED_NONE
    if cfg[C_DER_ENABLED] != 0.0 and persist(
            st, S_DER_SINCE, S_DER_LAST, t_s, abs(dy) >= zd and known,
            cfg[C_DER_TIME_S]):
        fired = FIRED_DERIVATIVE
    if cfg[C_HIGH_ENABLED] != 0.0 and persist(
            st, S_HIGH_SINCE, S_HIGH_LAST, t_s, abs(y) >= z, cfg[C_HIGH_TIME_S]):
        if fired == FIRED_NONE:
            fired = FIRED_HIGH
    quiet = abs(y) < z / 2 and abs(dy) < zd / 2
    healthy = persist(st, S_OK_SINCE, S_OK_LAST, t_s, quiet, cfg[C_RECOVERY_S])
    if fired == FIRED_NONE and (quiet or cfg[C_QUIET_LEARN] == 0.0) and st[S_HAVE_T] != 0.0:
        signal_learn(st, 0, cfg[C_RMS_TAU_S], t_s - st[S_T])
    st[S_T], st[S_HAVE_T] = t_s, 1.0
    return 2 * fired + (1 if healthy else 0)


_JIT = jit_together(globals(), ("update",),
                    entries={"update": "float64[::1], float64[::1]" + ", float64" * 4})
#: :func:`update` as Python calls it: compiled, or the plain function
update_kernel = _JIT.get("update", update)
