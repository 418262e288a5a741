"""`synthair thresholds`: Eq. 39-40 where valid, the empirical fallback where not."""

from __future__ import annotations

import numpy as np
from conftest import ALFA

from synthair_companion.cli import main
from synthair_companion.monitors.calibration import (
    SignalSeries,
    max_sustained,
    p_hour,
    propose,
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
