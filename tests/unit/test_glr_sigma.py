"""The GLR's sigma (monitors/residual.py, glr_sigma) on residuals with known answers: the
variance per second of a white and of a correlated residual, and the floor where that
cannot stand."""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.monitors import residual as R
from synthair_companion.monitors.config import PitotSection

RATE_HZ = 10.0
DT = 1.0 / RATE_HZ
RC = R.residual_config(PitotSection())
FLOOR = PitotSection().glr.noise_mps


def _learnt(d):
    s = R.residual_state()
    for x in d:
        R.deviation_learn(s, RC, float(x), DT)
    return s


def test_a_white_residual_is_read_as_its_variance_per_second():
    """White at 10 Hz, RMS 1.5 m/s (the SITL plane's broadband pitot noise is of this
    kind): its variance per second is 1.5^2 x 0.1 s, sigma 0.47 m/s, where its RMS and
    the floor (1.2) would say 1.5. With the estimate's 0.5 m/s: sqrt(0.25 + 0.225)."""
    s = _learnt(np.random.default_rng(1).normal(0.0, 1.5, int(600 * RATE_HZ)))
    want = math.sqrt(0.5 ** 2 + 1.5 ** 2 * DT)
    assert math.isclose(R.glr_sigma(s, RC, 0.5, False), want, rel_tol=0.15)
    assert R.sigma_total(s, RC, 0.5) > 1.5
    # where the caller keeps the floor (a force model, a hover): the floor and the RMS
    assert R.glr_sigma(s, RC, 0.5, True) == R.sigma_total(s, RC, 0.5)


def test_a_correlated_residual_keeps_its_long_run_sigma():
    """First-order correlated over T = 2 s, RMS 1 m/s: 2 tau Var(EMA_tau) = 2 T s^2
    tau / (tau + T) = 3.33 m^2/s^2 (tau = LR_TAU_S, 10 s), 1.83 m/s, above the RMS and
    the floor: the GLR does not read a gust as a ramp. The mean square learns over a
    minute, a few correlation times of the low-pass, so one reading scatters by about a
    third: the mean of its square over an hour is the test (about 8 % scatter)."""
    rng = np.random.default_rng(2)
    t_corr, n = 2.0, int(3600 * RATE_HZ)
    a = math.exp(-DT / t_corr)
    e = rng.normal(0.0, math.sqrt(1.0 - a * a), n)
    s = R.residual_state()
    x, seen = rng.normal(), []
    for k in range(n):
        x = a * x + e[k]
        R.deviation_learn(s, RC, x, DT)
        if k >= 120 * RATE_HZ and k % int(10 * RATE_HZ) == 0:
            seen.append(R.glr_sigma(s, RC, 0.0, False) ** 2)
    tau = R.LR_TAU_S
    want = 2.0 * t_corr * tau / (tau + t_corr)
    assert math.isclose(float(np.mean(seen)), want, rel_tol=0.2), (np.mean(seen), want)
    assert math.sqrt(want) > FLOOR


def test_before_the_long_run_sigma_is_known_the_floor_stands():
    """15 s learnt: dev_rms is known (10 s), lr_sigma not (its low-pass runs 10 s, then
    its mean square 10 s): the GLR reads the floor and the RMS."""
    s = _learnt(np.random.default_rng(3).normal(0.0, 0.3, int(15 * RATE_HZ)))
    assert R.lr_sigma(s, RC) == 0.0
    assert math.isclose(R.glr_sigma(s, RC, 0.2, False), math.hypot(0.2, FLOOR))
