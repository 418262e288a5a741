"""The innovation detectors' noise-raised thresholds (monitors/detector_kernel.py): the
noise is learnt only while the signal is quiet, and it raises a threshold at most to
NOISE_CEILING times its configured value."""

from __future__ import annotations

import numpy as np

from synthair_companion.monitors.config import AccelSection
from synthair_companion.monitors.sensors import NOISE_CEILING, AxisMonitor

RATE_HZ = 25.0


def _run(monitor, values, t0=0.0, stop=True):
    """Feed ``values`` at 25 Hz; the first time it fired, or None. ``stop=False`` feeds
    them all."""
    first = None
    for k, x in enumerate(values):
        fired, _ = monitor.update(t0 + k / RATE_HZ, float(x))
        if fired and first is None:
            first = t0 + k / RATE_HZ
            if stop:
                break
    return first


def test_a_fault_that_builds_up_slowly_is_not_learnt_as_noise():
    """The z axis (4 m/s^2 for 2 s at 0.1 Hz): 60 s of healthy noise, then an innovation
    that grows to -10 m/s^2 over 8 s and stays (a skew stuck in the hover position as
    the wing takes the weight). Learnt as noise, the threshold would outrun it."""
    rng = np.random.default_rng(1)
    ax = AxisMonitor(AccelSection(), axis=2)
    assert _run(ax, rng.normal(0.0, 0.8, int(60 * RATE_HZ))) is None
    n = int(40 * RATE_HZ)
    t = np.arange(n) / RATE_HZ
    fault = np.clip(-10.0 * t / 8.0, -10.0, 0.0) + rng.normal(0.0, 0.8, n)
    fired = _run(ax, fault, t0=60.0)
    assert fired is not None and fired - 60.0 < 12.0, fired


def test_noise_raises_a_threshold_at_most_to_its_ceiling():
    """Very noisy innovations (white noise of 30 m/s^2 sigma, 0.1 Hz low-passed) raise
    the x threshold (1.25 m/s^2) by 6 times their RMS, about 10 m/s^2, but a step of 1.2
    times the ceiling (6 m/s^2) still fires."""
    rng = np.random.default_rng(2)
    cfg = AccelSection()
    ax = AxisMonitor(cfg, axis=0)
    _run(ax, rng.normal(0.0, 30.0, int(600 * RATE_HZ)), stop=False)
    assert 6.0 * ax.sig.value_rms > NOISE_CEILING * cfg.high.threshold
    step = 1.2 * NOISE_CEILING * cfg.high.threshold
    assert _run(ax, np.full(int(20 * RATE_HZ), step), t0=600.0) is not None
