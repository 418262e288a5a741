"""Second-order Butterworth low-pass, causal, vectorised over channels.

Paper Section V: every input and measurement is prefiltered with a 2nd-order
Butterworth at 5 Hz so that inputs and measurements carry the same lag. Discretised
by the bilinear transform with frequency pre-warping (the same coefficients as
``scipy.signal.butter(2, fc, fs=fs)``, checked in the tests).
"""

from __future__ import annotations

import math

import numpy as np


def butter2_coefficients(cutoff_hz: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the 2nd-order low-pass; a[0] = 1."""
    if not 0 < cutoff_hz < rate_hz / 2:
        raise ValueError(f"cutoff {cutoff_hz} Hz must be in (0, {rate_hz / 2}) Hz")
    k = math.tan(math.pi * cutoff_hz / rate_hz)
    k2 = k * k
    sqrt2 = math.sqrt(2.0)
    norm = 1.0 / (1.0 + sqrt2 * k + k2)
    b = np.array((k2 * norm, 2.0 * k2 * norm, k2 * norm))
    a = np.array((1.0, 2.0 * (k2 - 1.0) * norm, (1.0 - sqrt2 * k + k2) * norm))
    return b, a


class Butter2:
    """Direct form II transposed biquad over ``n`` channels.

    ``cutoff_hz=None`` makes it a pass-through (prefilter disabled). The first sample
    initialises the state at steady state so the output does not start from zero.
    """

    __slots__ = ("b", "a", "z1", "z2", "primed", "enabled")

    def __init__(self, n: int, cutoff_hz: float | None, rate_hz: float):
        self.enabled = cutoff_hz is not None
        if self.enabled:
            self.b, self.a = butter2_coefficients(cutoff_hz, rate_hz)
        self.z1 = np.zeros(n)
        self.z2 = np.zeros(n)
        self.primed = False

    def reset(self) -> None:
        self.primed = False

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if not self.enabled:
            return x
        b0, b1, b2 = self.b
        _, a1, a2 = self.a
        if not self.primed:
            # steady state for a constant input x: y = x
            self.z1 = (b1 + b2 - a1 - a2) * x
            self.z2 = (b2 - a2) * x
            self.primed = True
        y = b0 * x + self.z1
        self.z1 = b1 * x - a1 * y + self.z2
        self.z2 = b2 * x - a2 * y
        return y
