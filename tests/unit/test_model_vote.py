"""The vote of pitot, estimate and held-wind reference (monitors/model_vote.py)."""

from __future__ import annotations

import math

from synthair_companion.monitors.config import ModelVoteSection
from synthair_companion.monitors.model_vote import ModelVote

#: a steady 5 m/s wind from the north-west and a vehicle flying east at 20 m/s air speed
WIND = (3.0, -4.0, 0.0)
AIR = (0.0, 20.0, 0.0)
GROUND = tuple(a + w for a, w in zip(AIR, WIND, strict=True))
DT = 0.1


def _fly(vote, t0, t1, pitot, airspeed, wind=WIND, suspect=True):
    """Feed samples from t0 to t1; the times the vote leaned and confirmed."""
    leaned, confirmed = [], []
    t = t0
    while t < t1 - 1e-9:
        if vote.update(t, pitot(t), airspeed(t), wind, GROUND, True, suspect=suspect):
            confirmed.append(t)
        if vote.leaning:
            leaned.append(t)
        t = round(t + DT, 6)
    return leaned, confirmed


def _agreed(vote, pitot_bias=0.0):
    speed = math.hypot(*AIR)
    _fly(vote, 0.0, 10.0, lambda t: speed + pitot_bias, lambda t: speed)
    assert vote.fresh(10.0) and abs(vote.reference_mps - speed) < 1e-6


def test_a_dragged_estimate_is_the_model_not_the_pitot():
    """The estimate falls 5 m/s (its wind dragged along) while the pitot stays: the
    vote leans to the model at once and confirms after time_s."""
    vote = ModelVote(ModelVoteSection())
    _agreed(vote)
    dragged = (WIND[0], WIND[1] + 5.0, 0.0)
    leaned, confirmed = _fly(vote, 10.0, 12.0, lambda t: 20.0, lambda t: 15.0, wind=dragged)
    assert leaned[0] == 10.0
    assert confirmed and abs(confirmed[0] - 10.3) < 1e-6


def test_a_failed_pitot_never_looks_like_the_model():
    """The pitot drops (0 m/s) or ramps away while the estimate stays on the reference."""
    for pitot in (lambda t: 0.0, lambda t: 20.0 - 2.5 * (t - 10.0), lambda t: 30.0):
        vote = ModelVote(ModelVoteSection())
        _agreed(vote)
        leaned, confirmed = _fly(vote, 10.0, 20.0, pitot, lambda t: 20.0)
        assert leaned == [] and confirmed == []


def test_each_opinion_is_taken_from_its_offset_at_the_agreement():
    """A pitot that reads 1 m/s under the estimate in healthy flight still sides with
    the reference when the estimate is dragged."""
    vote = ModelVote(ModelVoteSection())
    _agreed(vote, pitot_bias=-1.0)
    assert abs(vote.pitot_offset_mps + 1.0) < 1e-6
    dragged = (WIND[0], WIND[1] + 5.0, 0.0)
    leaned, _ = _fly(vote, 10.0, 11.0, lambda t: 19.0, lambda t: 15.0, wind=dragged)
    assert leaned


def test_no_suspect_input_no_vote_but_the_wind_is_kept():
    vote = ModelVote(ModelVoteSection())
    _fly(vote, 0.0, 10.0, lambda t: 20.0, lambda t: 20.0, suspect=False)
    assert vote.fresh(10.0)
    dragged = (WIND[0], WIND[1] + 5.0, 0.0)
    leaned, confirmed = _fly(vote, 10.0, 12.0, lambda t: 20.0, lambda t: 15.0, wind=dragged,
                             suspect=False)
    assert leaned == [] and confirmed == [] and vote.withheld == 0


def test_a_held_wind_older_than_max_age_is_no_reference():
    vote = ModelVote(ModelVoteSection(max_age_s=5.0))
    _agreed(vote)
    dragged = (WIND[0], WIND[1] + 5.0, 0.0)
    leaned, _ = _fly(vote, 16.0, 18.0, lambda t: 20.0, lambda t: 15.0, wind=dragged)
    assert leaned == [] and not vote.fresh(16.0)


def test_a_small_disagreement_is_not_voted_on():
    vote = ModelVote(ModelVoteSection())
    _agreed(vote)
    dragged = (WIND[0], WIND[1] + 2.0, 0.0)
    leaned, _ = _fly(vote, 10.0, 12.0, lambda t: 20.0, lambda t: 18.0, wind=dragged)
    assert leaned == []


def test_nothing_without_a_velocity_or_an_estimate_to_trust():
    vote = ModelVote(ModelVoteSection())
    _agreed(vote)
    assert not vote.update(10.0, 20.0, 15.0, WIND, None, True)
    assert not vote.update(10.1, 20.0, 15.0, WIND, (math.nan, 1.0, 0.0), True)
    assert not vote.update(10.2, 20.0, 15.0, WIND, GROUND, False)
    assert not vote.leaning


def test_a_failed_model_input_names_itself_in_the_statustext():
    """WARNING, the input named, at most 50 characters; the pitot is not mentioned."""
    from synthair_companion.monitors.events import Event
    from synthair_companion.service.alerts import STATUSTEXT_MAX, event_text

    for kind, crit, inp, text in (
            ("rpm_fault", "model_vote", "pusher_rpm",
             "PUSHER RPM FAULT model_vote, model excluded"),
            ("skew_fault", "accel_z_innovation_high", "skew",
             "SKEW FAULT accel_z_innovation_high, model excluded"),
            ("rpm_fault", "hover_lift", "hover_rpm", "HOVER RPM FAULT hover_lift, model excluded"),
            ("accel_fault", "gnss_consistency", "accel_x",
             "ACCEL X FAULT gnss_consistency, excluded"),
            ("accel_fault", "accel_z_innovation_high", "accel_z",
             "ACCEL Z FAULT accel_z_innovation_high, excluded")):
        sev, got = event_text(Event(1.0, kind, "detected", crit, {"input": inp}), None)
        assert (sev, got) == (4, text) and len(got) <= STATUSTEXT_MAX
