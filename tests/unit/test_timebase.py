"""The autopilot's boot clock (mavlink/timebase.py): one table of the messages that
carry it, read by the decoder, and one rule for reboots and jumps."""

from __future__ import annotations

import pytest

from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.mavlink.timebase import (
    BOOT_CLOCK_FIELDS,
    REBOOT_FRAMES,
    REBOOT_STEP_S,
    TimeBase,
)
from synthair_companion.settings.profile import load_profile


def _message(mtype: str, boot_s: float):
    """A message of ``mtype`` from the autopilot (system 1, component 1), every field 0
    but its boot clock."""
    cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{mtype}")]
    args = [[0] * cls.array_lengths[i] if cls.array_lengths[i] else 0
            for i in range(len(cls.fieldnames))]
    m = cls(*args)
    field, unit_s = BOOT_CLOCK_FIELDS[mtype]
    setattr(m, field, int(round(boot_s / unit_s)))
    m._header = mavlink.MAVLink_header(m.id, srcSystem=1, srcComponent=1)
    return m


@pytest.mark.parametrize("mtype", sorted(BOOT_CLOCK_FIELDS))
def test_each_message_of_the_table_sets_the_decoders_time_base(mtype):
    dec = Decoder(load_profile("vsqp").inputs)
    assert mtype in dec.types  # the table names only messages the decoder reads
    dec.decode(_message(mtype, 100.0), 1000.0)
    assert dec.time_offset_s == pytest.approx(900.0)


def test_the_clock_going_back_and_staying_back_restarts_the_time_base():
    tb = TimeBase()
    assert tb.stamp(100.0, 1000.0) == 1000.0
    assert tb.stamp(101.0, 1001.3) == 1001.0  # arrival jitter does not move the base
    assert tb.stamp(101.0 - 0.9 * REBOOT_STEP_S, 1001.4) == pytest.approx(1000.1)
    assert tb.reboots == 0  # out of order, not a reboot
    assert tb.stamp(2.0, 1002.0) is None  # one frame behind: held out
    assert tb.stamp(101.2, 1002.1) == pytest.approx(1001.2)  # the clock goes on
    # rebooted: REBOOT_FRAMES frames on the new clock over REBOOT_SPAN_S with its
    # HEARTBEAT among them, then the base is taken again from the frame that confirms
    tb.clock.heartbeat()  # (no run yet: not evidence)
    got = [tb.stamp(2.0 + 0.1 * k, 1003.0 + 0.1 * k) for k in range(REBOOT_FRAMES)]
    assert got == [None] * REBOOT_FRAMES and tb.reboots == 0
    tb.clock.heartbeat()
    assert tb.stamp(2.5, 1003.5) == 1003.5 and tb.reboots == 1
    assert tb.stamp(2.6, 1003.6) == pytest.approx(1003.6)


def test_a_frame_far_ahead_of_the_clock_is_held_out_and_nothing_moves():
    dec = Decoder(load_profile("vsqp").inputs)
    assert dec.decode(_message("ATTITUDE", 100.0), 1000.0)
    assert dec.decode(_message("ATTITUDE", 100.0 + 7200.0), 1000.1) == []  # 2 h ahead
    assert dec.stats.rejected["time jump"] == 1
    [s] = dec.decode(_message("ATTITUDE", 100.2), 1000.2)
    assert s.t_s == pytest.approx(1000.2) and dec.time_offset_s == pytest.approx(900.0)


def test_a_source_is_seen_per_input():
    """PX4 (px4-vtol: IMU and pitot from HIGHRES_IMU, the pitot failing over to VFR_HUD):
    HIGHRES_IMU without a differential pressure is still the IMU, and VFR_HUD becomes
    the pitot once HIGHRES_IMU has given none for failover_s."""
    from synthair_companion.core.samples import ImuSample, PitotSample

    inputs = load_profile("px4-vtol").inputs
    dec = Decoder(inputs)
    nan = float("nan")
    got = []
    for k in range(40):  # 4 s at 10 Hz
        imu = _message("HIGHRES_IMU", 10.0 + 0.1 * k)
        imu.zacc, imu.diff_pressure, imu.abs_pressure = -9.8, nan, 1000.0
        hud = mavlink.MAVLink_vfr_hud_message(18.0, 18.0, 0, 50, 100.0, 0.0)
        hud._header = mavlink.MAVLink_header(hud.id, srcSystem=1, srcComponent=1)
        rx = 1000.0 + 0.1 * k
        got += [(rx, s) for s in dec.decode(imu, rx) + dec.decode(hud, rx + 0.01)]
    assert sum(isinstance(s, ImuSample) for _, s in got) == 40
    pitot = [rx for rx, s in got if isinstance(s, PitotSample) and s.source == "VFR_HUD"]
    assert pitot and pitot[0] - 1000.0 <= inputs.failover_s + 0.15


def test_a_position_with_an_impossible_velocity_is_not_trusted_at_all():
    """GLOBAL_POSITION_INT at 300 m/s: neither its velocity nor its altitude is used."""
    dec = Decoder(load_profile("kinematic").inputs)
    m = _message("GLOBAL_POSITION_INT", 100.0)
    m.vx, m.alt, m.relative_alt = 30000, 0, 0
    assert dec.decode(m, 1000.0) == []
    assert dec.stats.rejected["GLOBAL_POSITION_INT: invalid velocity"] == 1
    m.vx, m.alt = 1500, 120_000
    kinds = {type(s).__name__ for s in dec.decode(m, 1000.1)}
    assert kinds == {"AltitudeSample", "VelocitySample"}
