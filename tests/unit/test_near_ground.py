"""No pitot verdict on or near the ground (issue 17): the takeoff detector's
``near_ground`` and the pitot monitor's suspension on it."""

from __future__ import annotations

import pytest

from synthair_companion.core import samples as S
from synthair_companion.core.takeoff import TakeoffDetector
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.monitors import pitot as P
from synthair_companion.monitors.config import PitotSection
from synthair_companion.settings.profile import TakeoffSection, load_profile


def _detector(**kw) -> TakeoffDetector:
    return TakeoffDetector(TakeoffSection(**kw))


def _landed(d: TakeoffDetector, state: int, t: float = 0.0) -> None:
    d.landed(S.LandedSample(t, t, state == mavlink.MAV_LANDED_STATE_ON_GROUND, "test",
                            state in (mavlink.MAV_LANDED_STATE_TAKEOFF,
                                      mavlink.MAV_LANDED_STATE_LANDING)))


def _alt(d: TakeoffDetector, h: float) -> None:
    d.altitude(S.AltitudeSample(0.0, 0.0, 100.0 + h, h))


def _vel(d: TakeoffDetector, t: float, vn: float) -> None:
    d.velocity(S.VelocitySample(t, t, (vn, 0.0, 0.0)))


def test_the_decoder_marks_takeoff_and_landing():
    dec = Decoder(load_profile("vsqp").inputs)
    seen = {}
    for state in (1, 2, 3, 4):
        m = mavlink.MAVLink_extended_sys_state_message(0, state)
        m._header = mavlink.MAVLink_header(m.id, srcSystem=1, srcComponent=1)
        (s,) = dec.decode(m, 100.0 + state)
        seen[state] = (s.on_ground, s.taking_off_or_landing)
    assert seen == {1: (True, False), 2: (False, False), 3: (False, True), 4: (False, True)}


@pytest.mark.parametrize("state, height, near", [
    (mavlink.MAV_LANDED_STATE_ON_GROUND, 0.0, True),
    (mavlink.MAV_LANDED_STATE_IN_AIR, 0.5, False),   # in the air by its own word
    (mavlink.MAV_LANDED_STATE_LANDING, 1.0, True),   # touching down
    (mavlink.MAV_LANDED_STATE_LANDING, 40.0, False),  # a landing approach: still judged
    (mavlink.MAV_LANDED_STATE_TAKEOFF, 2.9, True),
    (mavlink.MAV_LANDED_STATE_TAKEOFF, 3.1, False),
    (mavlink.MAV_LANDED_STATE_LANDING, None, True),  # height unknown: the cautious side
])
def test_with_the_autopilots_landed_state(state, height, near):
    d = _detector()
    if height is not None:
        _alt(d, height)
    _landed(d, state)
    assert d.near_ground is near


def test_without_a_landed_state_low_and_slow_is_near_the_ground():
    d = _detector()
    _alt(d, 10.0)
    _vel(d, 0.0, 1.0)  # first evidence: airborne (10 m up)
    assert d.in_air and not d.near_ground
    _alt(d, 1.0)
    _vel(d, 0.1, 1.0)
    assert d.in_air and d.near_ground  # a vertical landing, not yet 3 s on the ground
    _vel(d, 0.2, 20.0)
    assert not d.near_ground  # a fixed-wing low pass
    d2 = _detector()
    _vel(d2, 0.0, 10.0)  # no height known: judged as before
    assert d2.in_air and not d2.near_ground


def test_the_landed_state_off_in_the_profile_falls_back_to_height_and_speed():
    d = _detector(use_landed_state=False)
    _alt(d, 1.0)
    _vel(d, 0.0, 5.0)
    _landed(d, mavlink.MAV_LANDED_STATE_LANDING)
    assert d.in_air and not d.near_ground  # 5 m/s over the ground, the state ignored


def test_the_monitor_gives_no_verdict_near_the_ground():
    """A pitot reading 12 m/s of wind against a synthetic 2 m/s: 'high' at once in the
    air; near the ground, suspended with its reason and no event, for as long as the
    vehicle stays there."""
    syn = P.SyntheticView(2.0, 0.3, 0.0, 0.0, False, True)
    low = syn._replace(near_ground=True)
    mon = P.PitotMonitor(PitotSection())
    events = [e for k in range(200) for e in mon.sample(k * 0.05, 12.0, low)]
    assert events == [] and mon.suspended_reason == P.ON_GROUND and not mon.faulty
    mon = P.PitotMonitor(PitotSection())
    events = [e for k in range(200) for e in mon.sample(k * 0.05, 12.0, syn)]
    assert [e.state for e in events][:1] == ["detected"]
