"""The CUSUM across the samples it is not fed (monitors/cusum.py, cusum_update): a gap
under a second bridged, a longer one a restart."""

from __future__ import annotations

import math

from synthair_companion.monitors import cusum as C
from synthair_companion.monitors.config import CusumSection

CC = C.cusum_config(CusumSection())
SIGMA = 1.0


def _feed(s, t0_s, t1_s, r, dt=0.1):
    """The residual ``r`` every ``dt`` from ``t0_s`` to before ``t1_s``; the statistic."""
    stat, n = 0.0, round((t1_s - t0_s) / dt)
    for i in range(n):
        stat = C.cusum_update(s, CC, t0_s + i * dt, r, SIGMA, True)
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
    assert C.cusum_update(s, CC, 64.5, -4.0, SIGMA, True) == 0.0
    assert C.cusum_baseline(s) == -4.0 and C.cusum_statistic(s) == 0.0


def test_a_repeated_time_stamp_adds_nothing():
    s = C.cusum_state()
    _feed(s, 0.0, 60.0, -1.0)
    a = _feed(s, 60.0, 61.0, -4.0)
    assert C.cusum_update(s, CC, 60.9, -40.0, SIGMA, True) == a

