"""The pitot's ``high`` criterion blames the pitot only when the pitot moved, and no
verdict while a kinematic estimate hovers (issue 17: healthy flights in moderate
turbulence raised PITOT FAIL on the kinematic estimate's own wander)."""

from __future__ import annotations

import math

from synthair_companion.monitors import pitot as P
from synthair_companion.monitors.config import PitotSection

RATE_HZ = 20.0


def _fly(pitot_of, syn_of, duration_s: float, **view) -> tuple[list, P.PitotMonitor]:
    """Pitot and synthetic airspeed as functions of time; the criteria that fired."""
    mon = P.PitotMonitor(PitotSection())
    fired = []
    for k in range(int(duration_s * RATE_HZ)):
        t = k / RATE_HZ
        syn = P.SyntheticView(syn_of(t), 0.2, 0.0, 0.0, False, True, **view)
        fired += [e.criterion if e.stage == "failed" else f"{e.criterion} (suspect)"
                  for e in mon.sample(t, pitot_of(t), syn) if e.state == "detected"]
    return fired, mon


def _steady(t: float) -> float:
    """20 m/s with a little noise (an identical reading would be ``stuck``)."""
    return 20.0 + 0.1 * math.sin(3.1 * t)


def _away(t: float, start_s: float = 30.0, rate: float = 1.0, limit: float = 7.0) -> float:
    """0 until start_s, then growing at ``rate`` m/s per s to ``limit``."""
    return min(max(t - start_s, 0.0) * rate, limit)


def test_an_estimate_that_wanders_away_from_a_steady_pitot_is_not_failed():
    """The synthetic airspeed 7 m/s above a steady pitot within 7 s (the kinematic
    estimate in a gust it cannot see): the residual passes z_high, the pitot has not
    moved, no ``high``. Held for 50 s, no failed criterion blames the pitot (``low``
    and ``glr`` ask the same question); the suspect stage warns."""
    fired, _ = _fly(_steady, lambda t: 20.0 + _away(t), 37.0)
    assert "high" not in fired
    for rate in (1.0, 0.3):
        fired, _ = _fly(_steady, lambda t, r=rate: 20.0 + _away(t, rate=r), 80.0)
        assert fired == ["cusum (suspect)"], (rate, fired)


def test_a_pitot_that_drifts_away_from_a_steady_estimate_fails():
    """The same 7 m/s made by the pitot at 0.3 m/s^2: a failed criterion, after the
    suspect."""
    fired, _ = _fly(lambda t: _steady(t) - _away(t, rate=0.3), lambda t: 20.0, 80.0)
    assert fired == ["cusum (suspect)", "low"], fired


def test_a_pitot_that_moves_away_from_a_steady_estimate_is_high():
    """The same residual, made by the pitot reading 7 m/s low within 7 s (too slow for
    ``derivative``): ``high``."""
    fired, _ = _fly(lambda t: _steady(t) - _away(t), lambda t: 20.0, 37.0)
    assert fired[:1] == ["high"]


def test_no_verdict_while_a_kinematic_estimate_hovers():
    """hover_blind (the runner: hover rotors turning, no force model): suspended with its
    reason, nothing fires, however far the pitot is from the estimate."""
    fired, mon = _fly(lambda t: _steady(t) - _away(t, 5.0, 5.0, 15.0), lambda t: 20.0, 30.0,
                      hover_blind=True)
    assert fired == [] and mon.suspended_reason == P.HOVER_BLIND and not mon.faulty
