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

from synthair_companion.monitors.config import AccelSection, Criterion, GnssSection
from synthair_companion.monitors.criteria import FilteredSignal, Persistence


class InnovationDetector:
    """One scalar innovation: |x_f| >= Z for T, or |dx_f/dt| >= Z' for T' (Table 3);
    healthy again when both are below half their thresholds for ``recovery_s``."""

    def __init__(self, lowpass_hz: float, high: Criterion, derivative: Criterion,
                 recovery_s: float, noise_gain: float = 6.0):
        self.sig = FilteredSignal(lowpass_hz)
        self.noise_gain = noise_gain
        self._t: float | None = None
        self.high, self.derivative = high, derivative
        self.p_high = Persistence(high.time_s)
        self.p_der = Persistence(derivative.time_s)
        self.p_ok = Persistence(recovery_s)

    def reset(self) -> None:
        self.sig.reset()
        for p in (self.p_high, self.p_der, self.p_ok):
            p.reset()

    def update(self, t_s: float, x: float, floor: float = 0.0,
               rate_floor: float = 0.0) -> tuple[str | None, bool]:
        """(criterion fired or None, healthy-for-recovery). ``floor`` and ``rate_floor``
        raise the magnitude and derivative thresholds (e.g. to k sigma of the
        innovation, and k sigma per sample interval)."""
        y = self.sig.update(t_s, x)
        dy = self.sig.derivative
        z = max(self.high.threshold, floor, self.noise_gain * self.sig.value_rms)
        zd = max(self.derivative.threshold, self.noise_gain * self.sig.derivative_rms,
                 rate_floor)
        fired = None
        if self.derivative.enabled and self.p_der.update(
                t_s, abs(dy) >= zd and self.sig.noise_known):
            fired = "derivative"
        if self.high.enabled and self.p_high.update(t_s, abs(y) >= z):
            fired = fired or "high"
        quiet = abs(y) < z / 2 and abs(dy) < zd / 2
        healthy = self.p_ok.update(t_s, quiet)
        if fired is None and self._t is not None:
            self.sig.learn_noise(t_s - self._t)
        self._t = t_s
        return fired, healthy

    @property
    def value(self) -> float:
        return self.sig.value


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
        same = self._last_vel is not None and all(
            a == b or (math.isnan(a) and math.isnan(b))
            for a, b in zip(vel, self._last_vel, strict=True)
        )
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
    """One model specific-force axis (Table 3, a_xm row)."""

    def __init__(self, cfg: AccelSection):
        super().__init__(cfg.lowpass_hz, cfg.high, cfg.derivative, cfg.recovery_s,
                         cfg.noise_gain)
