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

    __slots__ = ("b", "a", "z1", "z2", "primed", "enabled", "_c", "_own_arrays")

    def __init__(self, n: int, cutoff_hz: float | None, rate_hz: float):
        self.enabled = cutoff_hz is not None
        if self.enabled:
            self.b, self.a = butter2_coefficients(cutoff_hz, rate_hz)
            self._c = (*(float(c) for c in self.b), float(self.a[1]), float(self.a[2]))
        self.z1 = np.zeros(n)
        self.z2 = np.zeros(n)
        self.primed = False
        self._own_arrays = False  # z1, z2 are arrays state_arrays() made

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
        self._own_arrays = False
        return y

    def filter_values(self, x: list[float]) -> list[float]:
        """The same filter on a list of floats, channel by channel: for nine channels
        this is faster than the six numpy calls of ``__call__`` and gives the same
        numbers (the same IEEE operations in the same order)."""
        if not self.enabled:
            return list(x)
        b0, b1, b2, a1, a2 = self._c
        if not self.primed:
            k1, k2 = b1 + b2 - a1 - a2, b2 - a2
            self.z1 = [k1 * v for v in x]
            self.z2 = [k2 * v for v in x]
            self.primed = True
            self._own_arrays = False
        z1, z2 = self.z1, self.z2
        if type(z1) is np.ndarray:  # the state the compiled step (or __call__) left
            z1, z2 = z1.tolist(), z2.tolist()
        y = [0.0] * len(x)
        n1 = [0.0] * len(x)
        n2 = [0.0] * len(x)
        for i, xi in enumerate(x):
            yi = b0 * xi + z1[i]
            y[i] = yi
            n1[i] = b1 * xi - a1 * yi + z2[i]
            n2[i] = b2 * xi - a2 * yi
        self.z1, self.z2 = n1, n2
        self._own_arrays = False
        return y


    def state_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The state as contiguous float64 arrays (the compiled filter step,
        ``step_kernel``, updates them in place): the same filter as
        :meth:`filter_values`, whose lists (or ``__call__``'s arrays) are copied once."""
        if not self._own_arrays:
            self.z1 = np.array(self.z1, dtype=np.float64).ravel()
            self.z2 = np.array(self.z2, dtype=np.float64).ravel()
            self._own_arrays = True
        return self.z1, self.z2


class _LearntRate:
    """The sample rate learnt from the intervals: a slow running mean of dt (so it is
    deterministic and stable). ``update`` says when it has moved by more than 20 % since
    the filter was designed, i.e. when the filter must be redesigned."""

    __slots__ = ("rate_hz", "_dt")

    def __init__(self):
        self.rate_hz: float | None = None
        self._dt: float | None = None

    def update(self, dt: float) -> bool:
        if dt > 0:
            self._dt = dt if self._dt is None else 0.95 * self._dt + 0.05 * dt
        if self.rate_hz is None or (
            self._dt is not None and abs(1.0 / self._dt - self.rate_hz) > 0.2 * self.rate_hz
        ):
            self.rate_hz = 1.0 / self._dt if self._dt else 25.0
            return True
        return False


class AdaptiveButter2:
    """A Butter2 whose sample rate is learnt from the sample intervals.

    The rate is a slow running mean of 1/dt (so it is deterministic and stable); the
    filter is redesigned only when it moves by more than 20 %. The cutoff is capped at
    ``max_fraction`` of the rate (a 5 Hz cutoff cannot run on a 10 Hz stream).
    """

    __slots__ = ("n", "cutoff_hz", "max_fraction", "_rate", "_f")

    def __init__(self, n: int, cutoff_hz: float | None, max_fraction: float = 0.4):
        self.n = n
        self.cutoff_hz = cutoff_hz
        self.max_fraction = max_fraction
        self._rate = _LearntRate()
        self._f: Butter2 | None = None

    @property
    def rate_hz(self) -> float | None:
        return self._rate.rate_hz

    def reset(self) -> None:
        if self._f is not None:
            self._f.reset()

    def __call__(self, x: np.ndarray, dt: float) -> np.ndarray:
        return self.design(dt)(x)

    def filter_values(self, x: list[float], dt: float) -> list[float]:
        """``__call__`` on a list of floats (see Butter2.filter_values)."""
        return self.design(dt).filter_values(x)

    def design(self, dt: float) -> Butter2:
        """The filter for a sample ``dt`` after the previous one: the rate learnt and
        the filter redesigned when it moved (what ``__call__`` runs; the compiled filter
        step, ``step_kernel``, runs the filter itself)."""
        if self._rate.update(dt):
            rate = self._rate.rate_hz
            fc = self.cutoff_hz
            if fc is not None:
                fc = min(fc, self.max_fraction * rate)
            self._f = Butter2(self.n, fc, rate)
        return self._f


class ScalarButter2:
    """The same adaptive 2nd-order low-pass for one channel, on Python floats (numpy's
    per-call overhead dominates for a single value)."""

    __slots__ = ("cutoff_hz", "max_fraction", "_rate", "_c", "_z1", "_z2", "_primed")

    def __init__(self, cutoff_hz: float, max_fraction: float = 0.4):
        self.cutoff_hz = cutoff_hz
        self.max_fraction = max_fraction
        self._rate = _LearntRate()
        self._c: tuple[float, float, float, float, float] | None = None
        self._z1 = self._z2 = 0.0
        self._primed = False

    def reset(self) -> None:
        self._primed = False

    @property
    def rate_hz(self) -> float | None:
        return self._rate.rate_hz

    def __call__(self, x: float, dt: float) -> float:
        if self._rate.update(dt):
            rate = self._rate.rate_hz
            b, a = butter2_coefficients(min(self.cutoff_hz, self.max_fraction * rate), rate)
            self._c = (float(b[0]), float(b[1]), float(b[2]), float(a[1]), float(a[2]))
        b0, b1, b2, a1, a2 = self._c
        if not self._primed:
            self._z1 = (b1 + b2 - a1 - a2) * x
            self._z2 = (b2 - a2) * x
            self._primed = True
        y = b0 * x + self._z1
        self._z1 = b1 * x - a1 * y + self._z2
        self._z2 = b2 * x - a2 * y
        return y
