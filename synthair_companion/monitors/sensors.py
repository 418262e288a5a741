"""Sensor monitors on the filter's innovations (paper VI.B, Tables 3-4).

Paper Table 4 -- which innovation a failed sensor disturbs:

    failed sensor   | disturbed innovations
    GNSS            | V_N, V_E, V_D
    skew sensor     | a_x, a_y, a_z
    hover RPM       | a_y, a_z
    pusher RPM      | a_x

A GNSS fault is detected on the V^E innovation norm (and its derivative) or on a
frozen velocity; a model-axis fault on that axis' innovation, low-passed hard (0.1 Hz)
because accelerometer noise hides small changes. The runner then isolates which
sensor it was and excludes the measurements it disturbs from the update.
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.compiled import HAVE_COMPILED
from synthair_companion.core.butterworth import MAX_FRACTION, butter2_coefficients
from synthair_companion.monitors import detector_kernel as K
from synthair_companion.monitors.config import AccelSection, Criterion, GnssSection
from synthair_companion.monitors.criteria import (
    SIGNAL_RMS_TAU_S,
    SIGNAL_WARMUP_S,
    Persistence,
    signal_reset,
)


def _same_reading(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """Equal component by component, NaN equal to NaN (a receiver's missing axis)."""
    for x, y in zip(a, b, strict=True):
        if x != y and not (math.isnan(x) and math.isnan(y)):
            return False
    return True


class InnovationDetector:
    """One scalar innovation: |x_f| >= Z for T, or |dx_f/dt| >= Z' for T' (Table 3);
    healthy again when both are below half their thresholds for ``recovery_s``
    (detector_kernel.py, on the state in one array; ``sig`` reads it). The criteria are
    fixed at construction."""

    def __init__(self, lowpass_hz: float, high: Criterion, derivative: Criterion,
                 recovery_s: float, noise_gain: float = 6.0, quiet_learn: bool = False):
        self.noise_gain = noise_gain
        self.high, self.derivative = high, derivative
        self._state = np.zeros(K.N_STATE)
        self._config = _kernel_config(lowpass_hz, high, derivative, recovery_s, noise_gain,
                                      quiet_learn)
        if not HAVE_COMPILED:  # plain Python indexes a list twice as fast as an array
            self._state, self._config = self._state.tolist(), self._config.tolist()
        self.sig = _SignalView(self._state, self._config)
        #: run the kernel as plain Python even where numba compiles it (what runs
        #: without numba; tests/acceptance/test_compiled_paths.py compares the two)
        self.plain = False

    def reset(self) -> None:
        _reset_state(self._state)

    def update(self, t_s: float, x: float, floor: float = 0.0,
               rate_floor: float = 0.0) -> tuple[str | None, bool]:
        """(criterion fired or None, healthy-for-recovery). ``floor`` and ``rate_floor``
        raise the magnitude and derivative thresholds (e.g. to k sigma of the
        innovation, and k sigma per sample interval)."""
        kernel = K.update if self.plain else K.update_kernel
        r = kernel(self._state, self._config, float(t_s), float(x), float(floor),
                   float(rate_floor))
        if r < 0:
            self._refused_cutoff()
        return _FIRED[r >> 1], bool(r & 1)

    def _refused_cutoff(self) -> None:
        """Raise what ``butter2_coefficients`` raises for the cutoff and rate."""
        c, st = self._config, self._state
        rate = float(st[K.STATE["rate_hz"]])
        cutoff = float(c[K.CONFIG["cutoff_hz"]])
        butter2_coefficients(min(cutoff, float(c[K.CONFIG["max_fraction"]]) * rate), rate)
        raise AssertionError("detector_kernel refused a cutoff butter2_coefficients takes")

    @property
    def value(self) -> float:
        return self.sig.value


_FIRED = (None, "derivative", "high")
#: the noise may raise a threshold to at most this multiple of its configured value
NOISE_CEILING = 4.0


def _kernel_config(lowpass_hz: float, high: Criterion, derivative: Criterion,
                   recovery_s: float, noise_gain: float, quiet_learn: bool) -> np.ndarray:
    cfg = np.zeros(K.N_CONFIG)
    for name, value in (
        ("cutoff_hz", lowpass_hz), ("max_fraction", MAX_FRACTION), ("noise_gain", noise_gain),
        ("high_threshold", high.threshold), ("high_time_s", high.time_s),
        ("high_enabled", 1.0 if high.enabled else 0.0),
        ("der_threshold", derivative.threshold), ("der_time_s", derivative.time_s),
        ("der_enabled", 1.0 if derivative.enabled else 0.0), ("recovery_s", recovery_s),
        ("rms_tau_s", SIGNAL_RMS_TAU_S), ("warmup_s", SIGNAL_WARMUP_S),
        ("noise_ceiling", NOISE_CEILING), ("quiet_learn", 1.0 if quiet_learn else 0.0),
    ):
        cfg[K.CONFIG[name]] = value
    return cfg


def _reset_state(st) -> None:
    """``InnovationDetector.reset``: the low-pass restarts from the next value
    (criteria.signal_reset; the learnt RMS is kept) and the criteria start afresh."""
    signal_reset(st, 0)
    for name in ("have_der_since", "have_high_since", "have_ok_since"):
        st[K.STATE[name]] = 0.0


class _SignalView:
    """The filtered innovation's readings (read-only)."""

    __slots__ = ("_st", "_cfg")

    def __init__(self, state: np.ndarray, config: np.ndarray):
        self._st, self._cfg = state, config

    @property
    def value(self) -> float:
        return float(self._st[K.STATE["value"]])

    @property
    def derivative(self) -> float:
        return float(self._st[K.STATE["derivative"]])

    @property
    def noise_known(self) -> bool:
        return bool(self._st[K.STATE["learnt_s"]] >= self._cfg[K.CONFIG["warmup_s"]])

    @property
    def derivative_rms(self) -> float:
        return math.sqrt(self._st[K.STATE["ms"]])

    @property
    def value_rms(self) -> float:
        return math.sqrt(self._st[K.STATE["vs"]]) if self.noise_known else 0.0


class GnssMonitor:
    """V^E innovation norm and frozen velocity."""

    def __init__(self, cfg: GnssSection):
        self.cfg = cfg
        self.innov = InnovationDetector(cfg.lowpass_hz, cfg.high, cfg.derivative,
                                        cfg.recovery_s, cfg.noise_gain)
        self.p_frozen = Persistence(cfg.frozen_time_s)
        self._last_vel: tuple[float, float, float] | None = None
        self.frozen = False

    def velocity_sample(self, t_s: float, vel: tuple[float, float, float], moving: bool) -> bool:
        """Frozen test on the raw samples: a moving vehicle's velocity is never
        repeated to the last bit (GLOBAL_POSITION_INT is in cm/s; a zeroed receiver
        repeats 0, 0, 0). ``moving``: the vehicle is known to move (estimate or the
        last trusted ground speed). Returns whether the velocity is frozen."""
        last = self._last_vel
        same = last is not None and _same_reading(vel, last)
        self._last_vel = vel
        self.frozen = self.p_frozen.update(t_s, same and moving)
        return self.frozen

    def innovation(self, t_s: float, norm: float, sigma: float,
                   interval_s: float) -> tuple[str | None, bool]:
        """``interval_s``: time since the previous fix; a healthy norm can move by a few
        sigma from one fix to the next, which is a derivative of sigma / interval."""
        k = self.cfg.sigma_gain
        rate_floor = k * sigma / interval_s if interval_s > 0 else 0.0
        return self.innov.update(t_s, norm, k * sigma, rate_floor)


class AxisMonitor(InnovationDetector):
    """One model specific-force axis (Table 3, a_xm row). Its noise is learnt only
    while quiet: a failed input (a skew stuck as the wing takes the weight) can build
    up over seconds. The GNSS monitor learns while nothing fires (quiet-only learning
    there gave a false innovation_high in a healthy hour of vsqp-transition, seed 6)."""

    def __init__(self, cfg: AccelSection, axis: int = 0):
        super().__init__(cfg.lowpass_hz, cfg.high_z if axis == 2 else cfg.high,
                         cfg.derivative, cfg.recovery_s, cfg.noise_gain, quiet_learn=True)
