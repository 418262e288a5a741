"""Second-order Butterworth low-pass, causal, vectorised over channels.

Paper Section V: every input and measurement is prefiltered with a 2nd-order
Butterworth at 5 Hz so that inputs and measurements carry the same lag. Discretised
by the bilinear transform with frequency pre-warping (the same coefficients as
``scipy.signal.butter(2, fc, fs=fs)``, checked in the tests).
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.compiled import jit_together

# The one source of the filter: the design, the biquad step and its priming, and the
# adaptive scalar low-pass on a state block, plain Python on floats. The compiled
# kernels (ekf_step, the pitot criteria, detector_kernel) call the compiled versions of
# these very functions; uncompiled, they call these.


def butter2_design(cutoff_hz: float, rate_hz: float) -> tuple[float, float, float, float,
                                                              float]:
    """(b0, b1, b2, a1, a2) of the 2nd-order low-pass (a0 = 1): bilinear transform with
    pre-warping, k = tan(pi fc / fs). The caller checks 0 < fc < fs / 2."""
    k = math.tan(math.pi * cutoff_hz / rate_hz)
    k2 = k * k
    sqrt2 = math.sqrt(2.0)
    norm = 1.0 / (1.0 + sqrt2 * k + k2)
    return (k2 * norm, 2.0 * k2 * norm, k2 * norm, 2.0 * (k2 - 1.0) * norm,
            (1.0 - sqrt2 * k + k2) * norm)


def biquad_prime(b1: float, b2: float, a1: float, a2: float, x: float
                 ) -> tuple[float, float]:
    """The state (z1, z2) at steady state for a constant input x (so y = x from the
    first sample, not a start from zero)."""
    return (b1 + b2 - a1 - a2) * x, (b2 - a2) * x


def biquad_step(b0: float, b1: float, b2: float, a1: float, a2: float, z1: float,
                z2: float, x: float) -> tuple[float, float, float]:
    """One sample of the direct form II transposed biquad: (y, z1', z2')."""
    y = b0 * x + z1
    return y, b1 * x - a1 * y + z2, b2 * x - a2 * y


#: The adaptive scalar low-pass's state block (``adaptive_lowpass``): the running mean
#: of dt and whether it is known, the rate the filter was designed for and whether there
#: is one, the coefficients, the biquad state and whether it is primed.
(LP_DT, LP_HAVE_DT, LP_RATE, LP_HAVE_RATE, LP_B0, LP_B1, LP_B2, LP_A1, LP_A2, LP_Z1,
 LP_Z2, LP_PRIMED) = range(12)
LP_SIZE = 12


def learn_rate(st, o: int, dt: float) -> bool:
    """The sample rate learnt from the intervals, in ``st[o + LP_DT .. o + LP_HAVE_RATE]``:
    a slow running mean of dt (deterministic and stable). True when the rate is new or
    has moved by more than 20 % since the filter was designed: design it anew."""
    if dt > 0:
        if st[o + LP_HAVE_DT] == 0.0:
            st[o + LP_DT] = dt
        else:
            st[o + LP_DT] = 0.95 * st[o + LP_DT] + 0.05 * dt
        st[o + LP_HAVE_DT] = 1.0
    have_dt = st[o + LP_HAVE_DT] != 0.0
    lp_dt = st[o + LP_DT]
    rate = st[o + LP_RATE]
    if st[o + LP_HAVE_RATE] == 0.0 or (have_dt and abs(1.0 / lp_dt - rate) > 0.2 * rate):
        st[o + LP_RATE] = 1.0 / lp_dt if (have_dt and lp_dt != 0.0) else 25.0
        st[o + LP_HAVE_RATE] = 1.0
        return True
    return False


def adaptive_lowpass(st, o: int, cutoff_hz: float, max_fraction: float, x: float,
                     dt: float) -> tuple[float, bool]:
    """The low-pass of ``x`` a sample ``dt`` after the previous one, on the state block
    at ``st[o:o + LP_SIZE]``. The rate is a slow running mean of dt (deterministic and
    stable); the filter is redesigned when the rate moves by more than 20 %, with the
    cutoff capped at ``max_fraction`` of it (a 5 Hz cutoff cannot run on a 10 Hz
    stream). (y, True), or (NaN, False) when no filter can be designed (the cutoff not
    in (0, rate / 2))."""
    if learn_rate(st, o, dt):
        rate = st[o + LP_RATE]
        fc = max_fraction * rate
        if not fc < cutoff_hz:  # min(cutoff_hz, max_fraction * rate), as Python's min
            fc = cutoff_hz
        if not (0 < fc and fc < rate / 2):
            return math.nan, False
        (st[o + LP_B0], st[o + LP_B1], st[o + LP_B2], st[o + LP_A1],
         st[o + LP_A2]) = butter2_design(fc, rate)
    b0, b1, b2 = st[o + LP_B0], st[o + LP_B1], st[o + LP_B2]
    a1, a2 = st[o + LP_A1], st[o + LP_A2]
    if st[o + LP_PRIMED] == 0.0:
        st[o + LP_Z1], st[o + LP_Z2] = biquad_prime(b1, b2, a1, a2, x)
        st[o + LP_PRIMED] = 1.0
    y, st[o + LP_Z1], st[o + LP_Z2] = biquad_step(b0, b1, b2, a1, a2, st[o + LP_Z1],
                                                   st[o + LP_Z2], x)
    return y, True


#: The default cap of a low-pass cutoff, as a fraction of the sample rate.
MAX_FRACTION = 0.4

# Compiled as one unit where numba runs: the kernels that call these (ekf_step, the
# pitot criteria, detector_kernel) are compiled with jit_together, which binds their
# compiled copies.
jit_together(globals(), ("butter2_design", "biquad_prime", "biquad_step", "learn_rate",
                         "adaptive_lowpass"))


def butter2_coefficients(cutoff_hz: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the 2nd-order low-pass as arrays; a[0] = 1."""
    if not 0 < cutoff_hz < rate_hz / 2:
        raise ValueError(f"cutoff {cutoff_hz} Hz must be in (0, {rate_hz / 2}) Hz")
    b0, b1, b2, a1, a2 = butter2_design(cutoff_hz, rate_hz)
    return np.array((b0, b1, b2)), np.array((1.0, a1, a2))
