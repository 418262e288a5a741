"""The ``drift`` criterion (monitors/drift.py) on residuals with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from synthair_companion.compiled import compiled_of
from synthair_companion.monitors import drift as D
from synthair_companion.monitors.config import DriftSection

RATE_HZ = 10.0


def _residual(seed: int, n: int, sigma: float = 0.8, tau_s: float = 1.0) -> np.ndarray:
    """A pitot-like residual: -1 m/s of estimator bias plus noise correlated over
    ``tau_s`` with RMS ``sigma`` (SITL's pitot: 0.8 m/s)."""
    rng = np.random.default_rng(seed)
    a = np.exp(-1.0 / (RATE_HZ * tau_s))
    x = np.empty(n)
    x[0] = 0.0
    w = rng.normal(0.0, sigma * np.sqrt(1 - a * a), n)
    for i in range(1, n):
        x[i] = a * x[i - 1] + w[i]
    return x - 1.0


DEFAULT = DriftSection()


def _run(rf, cfg=DEFAULT, step=D.drift_step, lift=None, judged=None, sigma_f=0.0):
    """Feed ``rf`` at RATE_HZ; the index of the first firing sample (None) and state."""
    s, c = D.drift_state(), D.drift_config(cfg)
    fired = None
    for i, r in enumerate(rf):
        ok = lift is not None
        gap = float(lift[i]) if ok else 0.0
        j = True if judged is None else bool(judged[i])
        sf = float(sigma_f[i]) if np.ndim(sigma_f) else sigma_f
        if (step(s, c, i / RATE_HZ, float(r), j, fired is None, ok, gap, sf)
                and fired is None):
            fired = i
    return fired, s


def _ramp(n0: int, n: int, rate_mps2: float) -> np.ndarray:
    t = (np.arange(n) - n0) / RATE_HZ
    return np.where(t > 0, rate_mps2 * t, 0.0)


@pytest.mark.parametrize("seed", range(1, 9))
def test_healthy_residual_never_fires(seed):
    fired, s = _run(_residual(seed, int(600 * RATE_HZ)))
    assert fired is None
    # the learnt wander is the 5 s low-pass's: well below the raw 0.8 m/s
    assert 0.1 < np.sqrt(s[D.S_MS]) < 0.6


@pytest.mark.parametrize("rate", [-0.13, 0.13, -0.1])
@pytest.mark.parametrize("seed", range(1, 5))
def test_drift_either_way_is_caught_before_4_mps(seed, rate):
    n0, n = int(150 * RATE_HZ), int(250 * RATE_HZ)
    drift = _ramp(n0, n, rate)
    fired, s = _run(_residual(seed, n) + drift)
    assert fired is not None and fired > n0
    assert 1.5 <= abs(drift[fired]) < 4.0
    assert np.sign(s[D.S_E]) == np.sign(rate)
    # judged against the wander before the drift, not one the drift taught
    assert s[D.S_NOISE] < 0.6


def test_the_estimates_sigma_raises_the_threshold_up_to_its_ceiling():
    """sigma_f (the failed stage's sigma of the estimate) raises the threshold to
    sigma_gain sigma_f: a 0.13 m/s^2 drift (3.9 m/s over the 30 s delay) is then caught
    at 2 x 1.5 m/s, and no later than the ceiling (3 x min_error_mps, 4.5 m/s) however
    large sigma_f is."""
    n0, n = int(150 * RATE_HZ), int(250 * RATE_HZ)
    rf = _residual(1, n) + _ramp(n0, n, -0.2)
    f0, s0 = _run(rf)
    f1, s1 = _run(rf, sigma_f=1.5)
    f2, s2 = _run(rf, sigma_f=50.0)
    assert f0 < f1 < f2
    assert s1[D.S_THRESHOLD] >= 3.0
    assert s2[D.S_THRESHOLD] == pytest.approx(4.5)


def _stages(rf, sigma_f, cfg=DEFAULT):
    """The first sample of each stage (suspect, failed; None: never) and the two
    thresholds at the first event (the judge learns until one is latched)."""
    s, c = D.drift_state(), D.drift_config(cfg)
    first = {D.DRIFT_SUSPECT: None, D.DRIFT_FAILED: None}
    at_first = None
    for i, r in enumerate(rf):
        got = D.drift_step(s, c, i / RATE_HZ, float(r), True, at_first is None, False,
                           0.0, sigma_f)
        if got != D.DRIFT_NONE and first[got] is None:
            first[got] = i
            if at_first is None:
                at_first = (float(s[D.S_THRESHOLD]), float(s[D.S_THRESHOLD_F]))
    return first[D.DRIFT_SUSPECT], first[D.DRIFT_FAILED], at_first


def test_two_stages_a_warning_at_the_threshold_the_action_at_failed_gain_times_it():
    """With sigma_f 1.2 m/s: a suspect once the drift passes 2 sigma_f (2.4 m/s), failed
    once it passes failed_gain (1.5) times that (3.6 m/s), each held for time_s; a step
    that stays between the two (a healthy kinematic estimate off on a straight leg) is
    only a suspect. Where the wander sets the threshold the same factor applies."""
    n0, n = int(150 * RATE_HZ), int(250 * RATE_HZ)
    drift = _ramp(n0, n, -0.1)
    sus, fail, thresholds = _stages(_residual(2, n) + drift, 1.2)
    assert sus is not None and fail is not None and n0 < sus < fail
    assert thresholds == pytest.approx((2.4, 3.6))
    assert 2.4 <= abs(drift[sus]) < abs(drift[fail])
    assert 3.6 <= abs(drift[fail]) < 4.5
    step = np.where(np.arange(n) > n0, -3.0, 0.0)
    sus, fail, _ = _stages(_residual(2, n) + step, 1.2)
    assert sus is not None and fail is None
    # the wander's term: sigma_f 0, the 0.3 m/s floor -> 1.5 / 2.25 m/s
    sus, fail, thresholds = _stages(_residual(2, n) + drift, 0.0)
    assert thresholds == pytest.approx((1.5, 2.25))
    # failed_gain 1: the stages are one (failed)
    sus, fail, thresholds = _stages(_residual(2, n) + drift, 1.2,
                                    DriftSection(failed_gain=1.0))
    assert sus is None and fail is not None and thresholds == pytest.approx((2.4, 2.4))


def test_a_drift_is_not_learnt_as_noise():
    """Without the delay (0.1 s) the judge learns a slow drift as it grows."""
    n0, n = int(150 * RATE_HZ), int(300 * RATE_HZ)
    rf = _residual(3, n) + _ramp(n0, n, -0.05)
    late = DriftSection(delay_s=0.1)
    f_delay, _ = _run(rf)
    f_none, s_none = _run(rf, late)
    assert f_delay is not None
    assert f_none is None or f_none > f_delay
    assert s_none[D.S_NOISE] > 0.6


def test_a_sigma_that_spikes_between_gnss_fixes_does_not_break_the_hold():
    """The SITL plane's kinematic sigma_f: 0.7 m/s after a GNSS fix, 1.4 on one sample
    in four before the next. Read sample by sample, each spike raised the threshold to
    2.8 m/s and restarted the 3 s hold; the low-pass of sigma_f the judge reads (as it
    reads the residual's) catches the drift as a steady sigma_f of their mean does."""
    n0, n = int(150 * RATE_HZ), int(300 * RATE_HZ)
    rf = _residual(9, n) + _ramp(n0, n, -0.1)
    spiky = np.where(np.arange(n) % 4 == 3, 1.4, 0.7)
    f_spiky, _ = _run(rf, sigma_f=spiky)
    f_mean, _ = _run(rf, sigma_f=float(spiky.mean()))
    assert f_mean is not None and f_spiky is not None
    assert abs(f_spiky - f_mean) <= 0.5 * RATE_HZ


def test_a_suspension_under_a_second_is_bridged():
    """One sample without a verdict every 5 s (the monitor suspended on a sigma spike)
    neither restarts the 5 s low-pass nor the hold: the drift is caught within a
    second of where it is with every sample judged. A gap of a second or more still
    restarts both."""
    n0, n = int(150 * RATE_HZ), int(250 * RATE_HZ)
    rf = _residual(10, n) + _ramp(n0, n, -0.13)
    f_all, _ = _run(rf)
    gaps = np.ones(n)
    gaps[int(100 * RATE_HZ)::int(5 * RATE_HZ)] = 0.0
    f_gaps, _ = _run(rf, judged=gaps)
    assert f_all is not None and f_gaps is not None
    assert abs(f_gaps - f_all) <= 1.0 * RATE_HZ
    long_gaps = np.ones(n)
    for k in range(int(100 * RATE_HZ), n, int(5 * RATE_HZ)):
        long_gaps[k:k + int(1.5 * RATE_HZ)] = 0.0  # 1.5 s off every 5 s: never 5 s run
    assert _run(rf, judged=long_gaps)[0] is None


def test_the_lift_reference_vetoes_what_it_does_not_see():
    n0, n = int(150 * RATE_HZ), int(250 * RATE_HZ)
    drift = _ramp(n0, n, -0.13)
    rf = _residual(2, n) + drift
    quiet = 2.0 + 0.3 * np.random.default_rng(5).standard_normal(n)
    assert _run(rf, lift=quiet)[0] is None  # a gust: the wing saw nothing
    # the pitot low against the lift as well (half of the residual's drop)
    fired, s = _run(rf, lift=quiet - 0.5 * drift)
    assert fired is not None and abs(drift[fired]) < 4.5
    assert s[D.S_GAP_DEV] > 0


def test_no_verdict_before_the_warm_up_and_none_while_not_judged():
    n = int(200 * RATE_HZ)
    rf = _residual(4, n) + _ramp(int(20 * RATE_HZ), n, -0.13)
    fired, _ = _run(rf, judged=np.zeros(n))
    assert fired is None
    # the first verdict needs 30 s learnt, read 30 s late (plus a snapshot interval)
    fired, _ = _run(rf)
    assert fired is None or fired / RATE_HZ >= 60.0
    fired, _ = _run(rf, DriftSection(warmup_s=5.0, delay_s=5.0))
    assert fired is not None and fired / RATE_HZ < 60.0


def test_a_latched_drift_settles_only_when_the_residual_is_back():
    n0, n = int(150 * RATE_HZ), int(400 * RATE_HZ)
    drift = _ramp(n0, n, -0.13)
    back = int(230 * RATE_HZ)
    drift[back:] = 0.0  # the pitot restored
    rf = _residual(6, n) + drift
    s, c = D.drift_state(), D.drift_config(DriftSection())
    settled_while_wrong = settled_after = False
    latched = False
    for i, r in enumerate(rf):
        if D.drift_step(s, c, i / RATE_HZ, float(r), True, not latched, False, 0.0, 0.0):
            latched = True
            s[D.S_LATCHED] = 1.0
        if latched:
            ok = D.drift_settled(s, c)
            if i < back:
                settled_while_wrong |= ok
            elif i > back + 10 * RATE_HZ:
                settled_after |= ok
    assert latched and not settled_while_wrong and settled_after


@pytest.mark.jit
def test_compiled_and_plain_agree():
    n0, n = int(150 * RATE_HZ), int(250 * RATE_HZ)
    rf = _residual(7, n) + _ramp(n0, n, 0.13)
    f_py, s_py = _run(rf)
    f_nb, s_nb = _run(rf, step=compiled_of(D.drift_step))
    assert f_py == f_nb
    np.testing.assert_allclose(s_nb, s_py, rtol=1e-12, atol=1e-12)


def test_a_repeated_time_stamp_neither_restarts_nor_moves_the_judge():
    n = int(250 * RATE_HZ)
    rf = _residual(8, n)
    s1, c = D.drift_state(), D.drift_config(DriftSection())
    s2 = D.drift_state()
    for i, r in enumerate(rf):
        t = i / RATE_HZ
        D.drift_step(s1, c, t, float(r), True, True, False, 0.0, 0.0)
        D.drift_step(s2, c, t, float(r), True, True, False, 0.0, 0.0)
        # the same time again, with an outlier: ignored
        assert not D.drift_step(s2, c, t, float(r) + 8.0, True, True, False, 0.0, 0.0)
    np.testing.assert_array_equal(s1, s2)
