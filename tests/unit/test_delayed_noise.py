"""The residual's noise as the CUSUM reads it (monitors/residual.py, cusum_sigma) on
residuals with known answers."""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.monitors import residual as R
from synthair_companion.monitors.config import PitotSection
from synthair_companion.monitors.criteria import ring_newest

RATE_HZ = 10.0
RC = R.residual_config(PitotSection())


def _learn(s, d, t0_s=0.0):
    """Fold the deviations ``d`` (one per sample at RATE_HZ from ``t0_s``) into dev_rms
    and lr_sigma, a snapshot at every sample, as pitot_sample does; the last time."""
    dt = 1.0 / RATE_HZ
    t = t0_s
    for x in d:
        t += dt
        R.noise_snapshot(s, RC, t)
        R.deviation_learn(s, RC, float(x), dt)
    return t


def _white(seed, n, rms):
    return np.random.default_rng(seed).normal(0.0, rms, n)


def _drift(n):
    return -0.1 * np.arange(1, n + 1) / RATE_HZ


def test_the_cusum_reads_the_noise_as_it_was_before_a_drift():
    """120 s of healthy residual (RMS 1.5 m/s, above the 1.2 m/s floor), then 30 s of a
    -0.1 m/s^2 drift: dev_rms and lr_sigma now have learnt the drift; the CUSUM reads
    them as they were 30 s ago, within the healthy values. sigma_total reads
    them as they are."""
    s = R.residual_state()
    t = _learn(s, _white(1, int(120 * RATE_HZ), 1.5))
    healthy = R.cusum_sigma(s, RC, t, 0.0)
    assert 1.3 < healthy < 1.7
    n = int(30 * RATE_HZ)
    t = _learn(s, _white(2, n, 1.5) + _drift(n), t)
    assert R.sigma_total(s, RC, 0.0) > 1.5 * healthy  # what the CUSUM read before
    assert R.cusum_sigma(s, RC, t, 0.0) <= healthy * 1.05
    # the estimate's own sigma still counts, at once
    assert R.cusum_sigma(s, RC, t, 2.0) >= 2.0


def test_a_noise_learnt_for_less_than_half_a_minute_is_read_as_it_is():
    """20 s of healthy residual, then the drift: the snapshot 30 s old had learnt under
    NOISE_MATURE_S (a flight's first verdicts, where the turbulence that follows may be
    stronger than what was learnt), so the noise is read as it is now."""
    s = R.residual_state()
    t = _learn(s, _white(3, int(20 * RATE_HZ), 1.5))
    n = int(30 * RATE_HZ)
    t = _learn(s, _white(4, n, 1.5) + _drift(n), t)
    assert R.cusum_sigma(s, RC, t, 0.0) == R.sigma_total(s, RC, 0.0)


def test_a_noise_that_falls_counts_at_once():
    """300 s at RMS 2.5 m/s, then 60 s at 1.3: the noise now, below the snapshot's."""
    s = R.residual_state()
    t = _learn(s, _white(5, int(300 * RATE_HZ), 2.5))
    t = _learn(s, _white(6, int(60 * RATE_HZ), 1.3), t)
    now = R.sigma_total(s, RC, 0.0)
    assert math.isclose(R.cusum_sigma(s, RC, t, 0.0), now)
    o = ring_newest(s, R.S_RING, R.RING_N, R.RING_W, t - R.NOISE_DELAY_S)
    assert o >= 0 and now < math.sqrt(s[o + R.R_DEV_MS])  # the snapshot had learnt more


def test_a_noise_learnt_for_half_a_minute_is_read_as_it_was():
    """45 s of healthy residual (lr_sigma's mean square, which starts LR_TAU_S late,
    past NOISE_MATURE_S), then 30 s of the drift: read as the snapshot before the
    drift, not as now."""
    s = R.residual_state()
    t = _learn(s, _white(9, int(45 * RATE_HZ), 1.5))
    n = int(30 * RATE_HZ)
    t = _learn(s, _white(10, n, 1.5) + _drift(n), t)
    assert R.cusum_sigma(s, RC, t, 0.0) < 0.9 * R.sigma_total(s, RC, 0.0)
