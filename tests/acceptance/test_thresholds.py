"""`synthair thresholds`: Eq. 39-40 where valid, the empirical fallback where not."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ALFA

from synthair_companion.cli import main
from synthair_companion.monitors.calibration import (
    SignalSeries,
    max_sustained,
    p_hour,
    propose,
    rice_proposal,
    upcrossings,
)
from synthair_companion.settings.service import load_config


def test_eq39_40():
    # 25 Hz, p_single 0.01, T = 0.12 s -> 3 samples: p_seq 1e-6, per hour 1-(1-1e-6)^90000
    assert np.isclose(p_hour(0.01, 25.0, 0.12), 1 - (1 - 1e-6) ** 90000)


def test_white_noise_uses_eq39_and_correlated_noise_the_empirical_rate():
    rng = np.random.default_rng(0)
    t = np.arange(0, 3600, 0.04)
    white = SignalSeries(list(t), list(rng.normal(0, 1, t.size)))
    p = propose("white", [white], 0.12, 1e-3)
    assert p.method == "eq39-40" and p.p_hour <= 1e-3
    assert 2.5 < p.threshold < 4.5  # ~ the 1e-3/h tail of a unit Gaussian, 3 samples
    walk = np.cumsum(rng.normal(0, 0.05, t.size))
    corr = SignalSeries(list(t), list(walk - walk.mean()))
    q = propose("walk", [corr], 0.25, 1e-3, floor=0.0)
    assert q.method == "empirical" and "autocorrelation" in q.note
    assert q.threshold >= max_sustained([corr], 0.25)


def test_command_writes_a_snippet_that_config_accepts(tmp_path, capsys):
    out = tmp_path / "thr.toml"
    assert main(["thresholds", str(ALFA), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "lag-1 autocorrelation" in text and "proposed" in text
    profile, service = load_config(out)
    assert service.monitors.pitot.derivative.threshold > 0
    assert service.monitors.pitot.high.threshold >= 5.5  # empirical: never looser than set
    # the lift test is offered on this flight: three tail fits, the largest proposed
    # (measured 3.19-4.09 for 0.1 % per flight hour) for its failed level, never below
    # the current 3.4
    assert "tail fits" in text and "lift test" in text
    assert 3.4 <= service.monitors.pitot.lift.failed_k_sigma <= 4.5
    assert service.monitors.pitot.lift.k_sigma == 2.5  # the suspect level is left alone


def _ar1(rng, hours: float, rate_hz: float = 10.0, tau_s: float = 1.0) -> SignalSeries:
    """A unit-variance Gauss-Markov signal (correlated over tau_s, as the lift score is)."""
    n = int(hours * 3600 * rate_hz)
    a = np.exp(-1.0 / (rate_hz * tau_s))
    e = rng.normal(0.0, np.sqrt(1 - a * a), n)
    x = np.empty(n)
    x[0] = rng.normal()
    for i in range(1, n):
        x[i] = a * x[i - 1] + e[i]
    return SignalSeries(list(np.arange(n) / rate_hz), list(x))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_rice_tail_fit_extrapolates_a_short_record_to_a_long_one(seed):
    """Fitted on 30 minutes of a correlated Gaussian signal, the level crossed at the
    rate that 20 hours show at 3.5 sigma comes out within half a sigma of 3.5 (3.51-3.97
    measured over these seeds; from 6 minutes 3.68-4.71, from 2 minutes 2.77-3.57: the
    spread the real flight's 1.8 minutes leave on the lift test's k_sigma)."""
    rng = np.random.default_rng(seed)
    long = _ar1(rng, 20.0)
    counts, hours = upcrossings([long], [3.5])
    target = counts[0] / hours
    assert 1.0 < target < 100.0  # the tail is populated enough to be a fair target
    n = 30 * 600
    short = SignalSeries(long.t[:n], long.x[:n])
    p = rice_proposal("ar1", [short], 2.5, target)
    assert p.proposed is not None and p.rates[0] <= p.rates[1]
    assert p.proposed_low - 0.5 <= 3.5 <= p.proposed + 0.5, p
    assert abs(p.hours - 0.5) < 1e-3


def test_rice_tail_fit_refuses_too_little_data():
    rng = np.random.default_rng(2)
    tiny = SignalSeries(list(np.arange(50) * 0.1), list(rng.normal(size=50)))
    p = rice_proposal("tiny", [tiny], 2.5, 1e-3)
    assert p.proposed is None and "not enough" in p.note
    assert rice_proposal("none", [SignalSeries()], 2.5, 1e-3).hours == 0.0
