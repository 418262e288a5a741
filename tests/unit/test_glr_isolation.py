"""The ramp GLR's isolation (monitors/glr.py, paper Table 4's logic): a ramp of the
residual is the pitot's only if the filtered pitot reading moved at least as far as the
synthetic airspeed since the fitted ramp's onset."""

from __future__ import annotations

import numpy as np
import pytest

from synthair_companion.monitors import glr as G
from synthair_companion.monitors.config import GlrSection

RATE_HZ = 10.0
SIGMA = 1.2


def _hits(pitot, synthetic):
    """Feed the filtered pitot and the synthetic airspeed at RATE_HZ; the first sample at
    which ``glr_hit`` fires (None: never) and the statistic's peak."""
    c = G.glr_config(GlrSection())
    s, buf = G.glr_state(), G.glr_window_array(True)
    first, peak = None, 0.0
    for k, (p, v) in enumerate(zip(pitot, synthetic, strict=True)):
        if G.glr_full(s, buf):
            buf = G.make_room(s, buf)
        rf = float(p - v)
        G.glr_update(s, c, buf, k / RATE_HZ, rf, float(v), SIGMA, False)
        peak = max(peak, s[G.S_STATISTIC])
        if first is None and G.glr_hit(s, c, rf, float(v), False):
            first = k
    return first, peak


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_ramp_of_the_estimate_is_not_the_pitots(seed):
    """An accelerometer bias (or a halved RPM) walks the force-model estimate down at 2
    m/s^2 while the pitot holds 20 m/s with 0.3 m/s of gusts: the residual ramps up as a
    pitot leak would, the statistic passes the threshold, and the criterion stays quiet.
    The same residual made by the pitot rising is caught within 2.5 s."""
    rng = np.random.default_rng(seed)
    n, n0 = 600, 300
    t = (np.arange(n) - n0) / RATE_HZ
    ramp = np.where(t > 0, 2.0 * t, 0.0)
    ramp = np.minimum(ramp, 6.0)
    gusts = 0.3 * rng.standard_normal(n)
    fired, peak = _hits(20.0 + gusts, 20.0 - ramp)
    assert peak >= 2 * GlrSection().threshold and fired is None
    fired, _ = _hits(20.0 + gusts + ramp, np.full(n, 20.0))
    assert fired is not None and 0 < (fired - n0) / RATE_HZ <= 2.5
