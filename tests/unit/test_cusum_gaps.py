"""The CUSUM across the samples it is not fed (monitors/cusum.py, cusum_update): a gap
under a second bridged, a longer one a restart; and across an estimate that converges:
its sigma halved, a quiet test restarts."""

from __future__ import annotations

import math

from synthair_companion.monitors import cusum as C
from synthair_companion.monitors.config import CusumSection

CC = C.cusum_config(CusumSection())
SIGMA = 1.0


def _feed(s, t0_s, t1_s, r, dt=0.1, sigma_est=0.5, learn=True):
    """The residual ``r`` every ``dt`` from ``t0_s`` to before ``t1_s``, the estimate's
    sigma ``sigma_est``; the statistic."""
    stat, n = 0.0, round((t1_s - t0_s) / dt)
    for i in range(n):
        stat = C.cusum_update(s, CC, t0_s + i * dt, r, SIGMA, sigma_est, learn)
    return stat


def test_a_gap_under_a_second_keeps_the_baseline_and_the_sums():
    """Baseline learnt at -1 m/s; then -4 m/s (3 sigma below, past k = 1) for 3 s, 0.3
    s not fed (a suspension), 3 s more: the sums go on from where they were and the
    baseline stays at -1 (restarted there, it relearnt -4 as a running mean and the
    drift was half absorbed)."""
    s = C.cusum_state()
    _feed(s, 0.0, 60.0, -1.0)
    a = _feed(s, 60.0, 63.0, -4.0)
    assert math.isclose(a, 2.0 * 3.0, rel_tol=0.05)
    b = _feed(s, 63.3, 66.3, -4.0)
    assert math.isclose(C.cusum_baseline(s), -1.0, abs_tol=0.15)  # learnt below h/4
    assert b >= a + 2.0 * 2.9  # the first sample's dt is the gap's 0.4 s: counted, not lost


def test_a_gap_of_a_second_or_more_restarts_from_the_next_sample():
    s = C.cusum_state()
    _feed(s, 0.0, 60.0, -1.0)
    _feed(s, 60.0, 63.0, -4.0)
    assert C.cusum_update(s, CC, 64.5, -4.0, SIGMA, 0.5, True) == 0.0
    assert C.cusum_baseline(s) == -4.0 and C.cusum_statistic(s) == 0.0


def test_a_repeated_time_stamp_adds_nothing():
    s = C.cusum_state()
    _feed(s, 0.0, 60.0, -1.0)
    a = _feed(s, 60.0, 61.0, -4.0)
    assert C.cusum_update(s, CC, 60.9, -40.0, SIGMA, 0.5, True) == a


def _converge(s, sigma_after):
    """12 s at +1.5 m/s with the estimate's sigma at 0.65 m/s; then, over 3 s, the
    residual to -1 and the sigma to ``sigma_after`` (the live trace: 143-146 s); 27 s
    more. The statistic."""
    _feed(s, 0.0, 12.0, 1.5, sigma_est=0.65)
    stat = 0.0
    for i in range(300):
        t = 12.0 + 0.1 * i
        f = min(t - 12.0, 3.0) / 3.0
        stat = C.cusum_update(s, CC, t, 1.5 - 2.5 * f, SIGMA,
                              0.65 + (sigma_after - 0.65) * f, True)
    return stat


def test_an_estimate_that_converges_restarts_the_baseline():
    """The live SITL quadplane (docs/fault-detection.md): a baseline of +1.5 m/s learnt
    while the estimate's sigma was 0.65 m/s; after a turn the sigma is 0.15 and the
    healthy residual -1. Kept, the baseline put the deviation at -2.5 m/s (2.5 sigma,
    past k = 1) and the sum climbed 1.5 per second to a healthy suspect; restarted
    once the low-passed sigma is below half, it is the new bias. (A residual that
    moves in a tenth of a second passes h/4 before the 2 s low-pass has fallen: then
    the test is not restarted, docs/fault-detection.md.)"""
    s = C.cusum_state()
    stat = _converge(s, 0.15)
    assert math.isclose(C.cusum_baseline(s), -1.0, abs_tol=0.05)
    assert stat < 1.0
    kept = C.cusum_state()  # the same residual with the sigma unchanged: a real drop
    assert _converge(kept, 0.65) >= CC[C.C_H]


def test_a_sigma_that_falls_during_a_drift_or_a_fault_keeps_the_sums():
    """Above h/4 (evidence gathered) or while not learning (a fault latched: the
    baseline is the healthy level recovery compares with) the test is not restarted."""
    s = C.cusum_state()
    _feed(s, 0.0, 60.0, -1.0, sigma_est=0.65)
    a = _feed(s, 60.0, 63.0, -4.0, sigma_est=0.65)  # 2 sigma s per second: 6 > h/4
    b = _feed(s, 63.0, 70.0, -4.0, sigma_est=0.1)
    assert b >= a + 2.0 * 6.5 and math.isclose(C.cusum_baseline(s), -1.0, abs_tol=0.15)
    latched = C.cusum_state()
    _feed(latched, 0.0, 60.0, -1.0, sigma_est=0.65)
    _feed(latched, 60.0, 70.0, -6.0, sigma_est=0.1, learn=False)
    assert math.isclose(C.cusum_baseline(latched), -1.0, abs_tol=0.01)
