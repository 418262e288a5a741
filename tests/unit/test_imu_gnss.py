"""Each accelerometer axis against the GNSS (monitors/imu_gnss.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from synthair_companion.monitors.config import ImuGnssSection
from synthair_companion.monitors.imu_gnss import ImuGnssConsistency

DT = 0.1  # 10 Hz fixes


def _yaw(deg: float) -> list[list[float]]:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]


def _fly(mon, t0, t1, bias_body, yaw_deg=lambda t: 30.0, noise=0.0, seed=1, dt=DT):
    """Fixes from t0 to t1 whose unexplained change is -R bias dt (an accelerometer that
    reads ``bias_body`` too much) plus white noise; the first time each axis failed and
    was healthy."""
    rng = np.random.default_rng(seed)
    first_failed, first_healthy = [None] * 3, [None] * 3
    t = t0
    while t < t1 - 1e-9:
        t = round(t + dt, 6)
        r = _yaw(yaw_deg(t))
        b = bias_body(t)
        e = [-(r[i][0] * b[0] + r[i][1] * b[1] + r[i][2] * b[2]) * dt
             + noise * dt * rng.standard_normal() for i in range(3)]
        failed, healthy = mon.fix(t, dt, e, r)
        for i in range(3):
            if failed[i] and first_failed[i] is None:
                first_failed[i] = t
            if healthy[i] and first_healthy[i] is None:
                first_healthy[i] = t
    return first_failed, first_healthy


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_biased_axis_is_named_in_the_body_frame_while_turning(axis):
    """A 2 m/s^2 bias on one axis, the vehicle turning at 10 deg/s: only that axis
    fails, once the 2 s window mean passes 1.5 m/s^2 (1.5 s) and holds 0.3 s, and its
    d_b says the reading is 2 too much."""
    mon = ImuGnssConsistency(ImuGnssSection())
    bias = [0.0, 0.0, 0.0]

    def b(t):
        return bias if t < 60.0 else [2.0 if i == axis else 0.0 for i in range(3)]

    failed, _ = _fly(mon, 0.0, 70.0, b, yaw_deg=lambda t: 10.0 * t, noise=0.3)
    assert failed[axis] is not None and 61.4 <= failed[axis] <= 62.2
    assert [f for i, f in enumerate(failed) if i != axis] == [None, None]
    assert mon.body_mps2[axis] == pytest.approx(-2.0, abs=0.2)


def test_healthy_noise_never_fails_and_a_noisy_axis_raises_its_own_threshold():
    """White noise of 0.3 m/s^2 per fix on every axis for 10 min: nothing; an axis
    whose quiet window mean swings by 0.6 m/s^2 has its threshold at 5 x that,
    at most the ceiling."""
    mon = ImuGnssConsistency(ImuGnssSection())
    failed, _ = _fly(mon, 0.0, 600.0, lambda t: [0.0, 0.0, 0.0], noise=0.3)
    assert failed == [None, None, None]
    assert [mon.threshold(i) for i in range(3)] == [1.5, 1.5, 1.5]
    noisy = ImuGnssConsistency(ImuGnssSection())
    _fly(noisy, 0.0, 600.0, lambda t: [0.0, 0.0, 0.6 * math.sin(0.5 * t)])
    assert 1.5 < noisy.threshold(2) < 4.0
    capped = ImuGnssConsistency(ImuGnssSection(ceiling_mps2=1.6))
    _fly(capped, 0.0, 600.0, lambda t: [0.0, 0.0, 0.6 * math.sin(0.5 * t)])
    assert capped.threshold(2) == 1.6


def test_recovery_needs_the_axis_quiet_for_recovery_s():
    """A 3 m/s^2 z bias from 30 to 40 s: failed within 1.5 s; healthy again once the
    window mean is below half the threshold (0.75, at 41.5 s) for recovery_s (5 s)."""
    mon = ImuGnssConsistency(ImuGnssSection())
    failed, _ = _fly(mon, 0.0, 40.0, lambda t: [0.0, 0.0, 3.0] if t >= 30.0 else [0.0] * 3)
    assert failed[2] is not None and 30.0 < failed[2] < 31.5
    _, healthy = _fly(mon, 40.0, 60.0, lambda t: [0.0, 0.0, 0.0])
    assert healthy[2] == pytest.approx(46.5, abs=0.15)


def test_no_verdict_across_a_gap_or_on_a_short_window():
    """A fix interval longer than max_gap_s (a choppy link) restarts the window: a
    bias seen over gaps is never judged."""
    mon = ImuGnssConsistency(ImuGnssSection())
    failed, _ = _fly(mon, 0.0, 30.0, lambda t: [3.0, 0.0, 0.0], dt=0.6)
    assert failed == [None, None, None] and mon.body_mps2 is None
    mon = ImuGnssConsistency(ImuGnssSection())
    assert mon.fix(0.1, 0.1, [math.nan, 0.0, 0.0], _yaw(0.0)) == ([False] * 3, [False] * 3)
