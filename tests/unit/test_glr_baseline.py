"""The ramp GLR's baseline (monitors/glr.py): it restarts from what it had learnt, not
from one noisy sample, and a freeze cannot outlast what a ramp in the window needs."""

from __future__ import annotations

import numpy as np
import pytest

from synthair_companion.monitors import glr as G
from synthair_companion.monitors.config import GlrSection

RATE_HZ = 10.0
SIGMA = 1.5  # the normalising sigma the monitor passes (per second)


def _feed(s, c, buf, t0, r, hold=False):
    """Feed residuals ``r`` at RATE_HZ from ``t0`` (``hold``: the monitor's hard freeze,
    a fault latched); returns the buffer and the statistic per sample."""
    stats = []
    for k, x in enumerate(r):
        if G.glr_full(s, buf):
            buf = G.make_room(s, buf)
        G.glr_update(s, c, buf, t0 + k / RATE_HZ, float(x), 20.0, SIGMA, hold)
        stats.append(s[G.S_STATISTIC])
    return buf, np.array(stats)


def test_a_restart_on_one_noisy_sample_does_not_lock_the_test():
    """A gap (a suspension) and then one residual 4 m/s off: before, the baseline took
    that sample, the statistic rose above a third of the threshold, the baseline froze
    there, and the test stayed blind for minutes (the SITL plane: 110 s). Now it
    restarts as a running mean, not frozen until it has learnt 10 s, and the statistic
    is quiet once the restart's first 2 s are past."""
    rng = np.random.default_rng(5)
    c = G.glr_config(GlrSection())
    s, buf = G.glr_state(), G.glr_window_array(False)
    buf, _ = _feed(s, c, buf, 0.0, rng.normal(-0.5, 0.6, 600))
    assert s[G.S_BASELINE] == pytest.approx(-0.5, abs=0.3)
    r = rng.normal(-0.5, 0.6, 600)
    r[0] = -4.5
    buf, stats = _feed(s, c, buf, 62.0, r)  # 2 s after the last sample: a restart
    assert s[G.S_BASELINE] == pytest.approx(-0.5, abs=0.3)
    assert stats[20:].max() < c[G.C_THRESHOLD] / 3


def test_a_freeze_ends_after_two_windows():
    """The estimator's bias moves by 2.5 m/s for good: the statistic rises and freezes
    the baseline, but not for longer than FREEZE_MAX_WINDOWS windows; then the baseline
    follows and the statistic falls back."""
    rng = np.random.default_rng(6)
    cfg = GlrSection()
    c = G.glr_config(cfg)
    s, buf = G.glr_state(), G.glr_window_array(False)
    buf, _ = _feed(s, c, buf, 0.0, rng.normal(0.0, 0.6, 600))
    buf, stats = _feed(s, c, buf, 60.0, rng.normal(2.5, 0.6, 1200))
    assert stats[:100].max() > c[G.C_THRESHOLD] / 3  # it did freeze
    cap_s = G.FREEZE_MAX_WINDOWS * cfg.window_s
    assert s[G.S_BASELINE] == pytest.approx(2.5, abs=0.3)
    assert stats[int((cap_s + 6 * G.BASELINE_TAU_S) * RATE_HZ):].max() < c[G.C_THRESHOLD] / 3


def test_a_latched_fault_holds_the_baseline_however_long():
    """The cap is on the statistic's freeze only: while the monitor holds the baseline
    (a fault latched) it does not learn the fault, for as long as the fault lasts."""
    rng = np.random.default_rng(8)
    c = G.glr_config(GlrSection())
    s, buf = G.glr_state(), G.glr_window_array(False)
    buf, _ = _feed(s, c, buf, 0.0, rng.normal(0.2, 0.6, 600))
    before = s[G.S_BASELINE]
    buf, _ = _feed(s, c, buf, 60.0, rng.normal(-8.0, 0.6, 1200), hold=True)
    assert s[G.S_BASELINE] == before


def test_a_ramp_is_still_judged_against_the_baseline_before_it():
    """A -2.5 m/s^2 ramp on a quiet residual: the baseline follows only until the
    statistic rises (then it is frozen, within the cap), so the fitted ramp is the
    fault's."""
    rng = np.random.default_rng(7)
    c = G.glr_config(GlrSection())
    s, buf = G.glr_state(), G.glr_window_array(False)
    buf, _ = _feed(s, c, buf, 0.0, rng.normal(0.3, 0.4, 600))
    t = np.arange(40) / RATE_HZ
    buf, stats = _feed(s, c, buf, 60.0, 0.3 + rng.normal(0.0, 0.4, 40) - 2.5 * t)
    assert s[G.S_BASELINE] == pytest.approx(0.3, abs=0.6)
    assert stats[-1] > c[G.C_THRESHOLD]
    assert s[G.S_SLOPE] == pytest.approx(-2.5, abs=0.6)
