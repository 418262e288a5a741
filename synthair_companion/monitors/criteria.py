"""Persistence criteria and residual conditioning shared by all monitors: one
implementation each, plain Python on float state arrays, compiled together
(``compiled.jit_together``); the compiled kernels that call them get
the compiled copies, everything else calls them as they are.

Paper Section VI.A: a fault is declared when |r| >= Z for a time T (criterion 1) or
|dr/dt| >= Z' for a time T' (criterion 2), on the low-pass filtered residual; dr/dt is
the finite difference of the filtered residual.
"""

from __future__ import annotations

import math

from synthair_companion.compiled import jit_together
from synthair_companion.core.butterworth import LP_PRIMED, LP_SIZE, adaptive_lowpass


def pmax(a, b):
    """Python's ``max(a, b)``: ``a`` unless ``b > a`` (so NaN behaves as in Python,
    compiled or not)."""
    return b if b > a else a


def pmin(a, b):
    """Python's ``min(a, b)``: ``a`` unless ``b < a``."""
    return b if b < a else a


def persist(st, since, last, t_s, condition, time_s):
    """A criterion's persistence on its state slots: True once ``condition`` has held
    for ``time_s``. ``st[since]``, ``st[last]``: when the condition started and the
    previous sample's time; ``st[since + 1]``, ``st[last + 1]``: 1.0 where they are set.

    Each sample stands for the interval since the previous one, so "held for T" at a
    10 Hz stream means two consecutive samples satisfy T = 0.12 s (the real shared
    flight's rates are 2.5-10 Hz; counting from the first sample's own time would add
    a whole sample period to every detection). One function for every monitor."""
    have_prev = st[last + 1] != 0.0
    prev = st[last]
    st[last] = t_s
    st[last + 1] = 1.0
    if not condition:
        st[since + 1] = 0.0
        return False
    if st[since + 1] == 0.0:
        # the condition is taken to have started one sample interval ago
        st[since] = prev if have_prev and t_s - prev < 1.0 else t_s
        st[since + 1] = 1.0
    return t_s - st[since] >= time_s - 1e-9


def held(st, since, last):
    """How long the condition of ``persist``'s slots has held [s]."""
    if st[since + 1] == 0.0 or st[last + 1] == 0.0:
        return 0.0
    return st[last] - st[since]


#: A persistence block (``persist_block``, ``held_block``): when the condition started
#: and the previous sample's time, each followed by its HAVE_ flag.
PS_SINCE, PS_HAVE_SINCE, PS_LAST, PS_HAVE_LAST = range(4)
PS_SIZE = 4


def persist_block(st, o, t_s, condition, time_s):
    """``persist`` on the persistence block at ``st[o:o + PS_SIZE]``."""
    return persist(st, o + PS_SINCE, o + PS_LAST, t_s, condition, time_s)


def held_block(st, o):
    """``held`` on the persistence block at ``o``: how long it has held [s]."""
    return held(st, o + PS_SINCE, o + PS_LAST)


class Persistence:
    """One criterion's persistence (``persist``) on a state of its own."""

    __slots__ = ("time_s", "_st")

    def __init__(self, time_s: float):
        self.time_s = time_s
        self._st = [0.0, 0.0, 0.0, 0.0]  # since, have since, last, have last

    def reset(self) -> None:
        self._st[1] = 0.0

    def update(self, t_s: float, condition: bool) -> bool:
        return persist(self._st, 0, 2, t_s, condition, self.time_s)

    @property
    def holding(self) -> bool:
        """The condition held at the last update (a hold in progress)."""
        return self._st[1] != 0.0

    @property
    def held_s(self) -> float:
        return held(self._st, 0, 2)


#: A filtered signal (the innovation detectors, detector_kernel.py; the pitot residual,
#: residual.py) is low-passed (butterworth.adaptive_lowpass) and differentiated (the
#: finite difference of the filtered value); the running RMS of the value and of the
#: derivative is learnt while the caller says the signal is healthy: a threshold below a
#: few times the healthy RMS would fire on noise alone, whatever vehicle the paper's
#: fixed value was set for. The RMS follows with time constant SIGNAL_RMS_TAU_S [s] (a
#: running mean over its first samples) and is trusted after SIGNAL_WARMUP_S [s].
SIGNAL_RMS_TAU_S = 30.0
SIGNAL_WARMUP_S = 2.0
#: A filtered signal's state block (``signal_update``, ``signal_learn``): the filtered
#: value and its derivative, the previous value and time (each with its HAVE_ flag), the
#: mean squares of the derivative and the value, the samples and the time they were
#: learnt from, then the low-pass's block (LP_SIZE slots).
(SIG_VALUE, SIG_DERIVATIVE, SIG_PREV, SIG_HAVE_PREV, SIG_PREV_T, SIG_HAVE_PREV_T, SIG_MS,
 SIG_VS, SIG_N, SIG_LEARNT_S, SIG_LP) = range(11)
SIG_SIZE = SIG_LP + LP_SIZE


def signal_update(st, o, cutoff_hz, max_fraction, t_s, x):
    """One sample ``x`` at ``t_s`` into the filtered signal at ``st[o:o + SIG_SIZE]``:
    (the filtered value, False where the low-pass cannot have that cutoff). A gap of a
    second or more, or time going back, restarts the low-pass from this sample."""
    have_prev_t = st[o + SIG_HAVE_PREV_T] != 0.0
    dt = t_s - st[o + SIG_PREV_T] if have_prev_t else 0.0
    if have_prev_t and not (0 < dt and dt < 1.0):
        st[o + SIG_LP + LP_PRIMED] = 0.0
        st[o + SIG_HAVE_PREV] = 0.0
        st[o + SIG_HAVE_PREV_T] = 0.0
        st[o + SIG_DERIVATIVE] = 0.0
        dt = 0.0
    y, designed = adaptive_lowpass(st, o + SIG_LP, cutoff_hz, max_fraction, x, dt)
    if st[o + SIG_HAVE_PREV] != 0.0 and dt > 0:
        st[o + SIG_DERIVATIVE] = (y - st[o + SIG_PREV]) / dt
    else:
        st[o + SIG_DERIVATIVE] = 0.0
    st[o + SIG_PREV] = y
    st[o + SIG_HAVE_PREV] = 1.0
    st[o + SIG_PREV_T] = t_s
    st[o + SIG_HAVE_PREV_T] = 1.0
    st[o + SIG_VALUE] = y
    return y, designed


def signal_reset(st, o):
    """The low-pass restarts from the next sample; the learnt RMS is kept."""
    st[o + SIG_LP + LP_PRIMED] = 0.0
    st[o + SIG_HAVE_PREV] = 0.0
    st[o + SIG_HAVE_PREV_T] = 0.0
    st[o + SIG_DERIVATIVE] = 0.0


def signal_learn(st, o, rms_tau_s, dt):
    """Fold the current value and derivative into their healthy mean squares
    (``dt``: the time this sample stands for; nothing outside (0, 1) s)."""
    if not (0 < dt and dt < 1.0):
        return
    st[o + SIG_N] += 1.0
    st[o + SIG_LEARNT_S] += dt
    a = dt / rms_tau_s  # max(min(dt / tau, 1), 1 / n): a running mean at first
    if 1.0 < a:
        a = 1.0
    if 1.0 / st[o + SIG_N] > a:
        a = 1.0 / st[o + SIG_N]
    d = st[o + SIG_DERIVATIVE]
    v = st[o + SIG_VALUE]
    st[o + SIG_MS] += a * (d * d - st[o + SIG_MS])
    st[o + SIG_VS] += a * (v * v - st[o + SIG_VS])


def ring_slot(st, next_t, slot_i, ring, n, width, t_s, period):
    """A ring of ``n`` snapshots of ``width`` slots each from ``st[ring]``, a snapshot's
    first slot its time (+inf while empty), one taken every ``period`` seconds
    (``st[next_t]``: when the next is due; ``st[slot_i]``: the slot it goes to, the
    oldest): the offset of the snapshot to write now, its time written, or -1 when
    none is due."""
    if t_s < st[next_t]:
        return -1
    o = ring + int(st[slot_i]) * width
    st[o] = t_s
    st[slot_i] = (st[slot_i] + 1.0) % n
    st[next_t] = t_s + period
    return o


def ring_newest(st, ring, n, width, t_max):
    """The offset of the newest snapshot of ``ring_slot``'s ring taken at or before
    ``t_max`` [s], -1 if there is none."""
    best = -1
    t_best = -math.inf
    for j in range(n):
        o = ring + j * width
        if st[o] <= t_max and st[o] > t_best:
            best = o
            t_best = st[o]
    return best


jit_together(globals(), ("pmax", "pmin", "persist", "held", "persist_block", "held_block",
                         "signal_update", "signal_reset", "signal_learn", "ring_slot",
                         "ring_newest"))  # from kernels


def finite(x: float | None) -> bool:
    return x is not None and math.isfinite(x)
