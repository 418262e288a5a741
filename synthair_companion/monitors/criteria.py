"""Persistence criteria and residual conditioning shared by all monitors.

Paper Section VI.A: a fault is declared when |r| >= Z for a time T (criterion 1) or
|dr/dt| >= Z' for a time T' (criterion 2), on the low-pass filtered residual; dr/dt is
the finite difference of the filtered residual.
"""

from __future__ import annotations

import math

from synthair_companion.core.butterworth import ScalarButter2


class Persistence:
    """Fires when a condition has held for ``time_s``.

    Each sample stands for the interval since the previous one, so "held for T" at a
    10 Hz stream means two consecutive samples satisfy T = 0.12 s (the real shared
    flight's rates are 2.5-10 Hz; counting from the first sample's own time would add
    a whole sample period to every detection).
    """

    __slots__ = ("time_s", "_since", "_last_t")

    def __init__(self, time_s: float):
        self.time_s = time_s
        self._since: float | None = None
        self._last_t: float | None = None

    def reset(self) -> None:
        self._since = None

    def update(self, t_s: float, condition: bool) -> bool:
        prev = self._last_t
        self._last_t = t_s
        if not condition:
            self._since = None
            return False
        if self._since is None:
            # the condition is taken to have started one sample interval ago
            self._since = prev if prev is not None and t_s - prev < 1.0 else t_s
        return t_s - self._since >= self.time_s - 1e-9

    @property
    def holding(self) -> bool:
        """The condition held at the last update (a hold in progress)."""
        return self._since is not None

    @property
    def held_s(self) -> float:
        if self._since is None or self._last_t is None:
            return 0.0
        return self._last_t - self._since


class FilteredSignal:
    """Low-passed signal, its finite-difference derivative, and the running RMS of the
    value and of the derivative (learnt only when the caller says the signal is
    healthy): a threshold below a few times the healthy RMS would fire on noise alone,
    whatever vehicle the paper's fixed value was set for."""

    __slots__ = ("_lp", "value", "derivative", "_prev", "_prev_t", "_ms", "_vs", "_n",
                 "_learnt_s")

    #: time constant of the running derivative RMS [s]
    RMS_TAU_S = 30.0

    def __init__(self, cutoff_hz: float):
        self._lp = ScalarButter2(cutoff_hz)
        self.value = 0.0
        self.derivative = 0.0
        self._prev: float | None = None
        self._prev_t: float | None = None
        self._ms = 0.0
        self._vs = 0.0
        self._n = 0
        self._learnt_s = 0.0

    def reset(self) -> None:
        self._lp.reset()
        self._prev = None
        self._prev_t = None
        self.derivative = 0.0

    def update(self, t_s: float, x: float) -> float:
        dt = t_s - self._prev_t if self._prev_t is not None else 0.0
        if self._prev_t is not None and not 0 < dt < 1.0:
            self.reset()
            dt = 0.0
        y = self._lp(x, dt)
        if self._prev is not None and dt > 0:
            self.derivative = (y - self._prev) / dt
        else:
            self.derivative = 0.0
        self._prev, self._prev_t, self.value = y, t_s, y
        return y

    def learn_noise(self, dt: float) -> None:
        """Fold the current derivative into the healthy RMS."""
        if not 0 < dt < 1.0:
            return
        self._n += 1
        self._learnt_s += dt
        a = max(min(dt / self.RMS_TAU_S, 1.0), 1.0 / self._n)
        self._ms += a * (self.derivative * self.derivative - self._ms)
        self._vs += a * (self.value * self.value - self._vs)

    #: the RMS is trusted after this much healthy signal [s]
    WARMUP_S = 2.0

    @property
    def noise_known(self) -> bool:
        return self._learnt_s >= self.WARMUP_S

    @property
    def derivative_rms(self) -> float:
        return math.sqrt(self._ms)

    def rms(self) -> tuple[float, float]:
        """(:attr:`value_rms`, :attr:`derivative_rms`): the detectors read both per
        sample."""
        return (math.sqrt(self._vs) if self._learnt_s >= self.WARMUP_S else 0.0,
                math.sqrt(self._ms))

    @property
    def value_rms(self) -> float:
        """RMS of the healthy filtered value (for innovations: their healthy size)."""
        return math.sqrt(self._vs) if self.noise_known else 0.0


def finite(x: float | None) -> bool:
    return x is not None and math.isfinite(x)
