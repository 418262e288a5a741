"""MSPv2 framing and MSP2_SENSOR_AIRSPEED against frames worked out by hand from the
INAV/ArduPilot conventions (struct layout of MSP::msp_airspeed_data_message_t,
CRC-8/DVB-S2 over flag..payload, ArduPilot's '$X<' parser)."""

from __future__ import annotations

import math
import struct

import pytest

from synthair_companion.outputs.msp import (
    ARDUPILOT_DEFAULT_RATIO,
    IDEAL_RATIO,
    MSP2_SENSOR_AIRSPEED,
    MspError,
    MspV2Parser,
    crc8_dvb_s2,
    decode_msp_v2,
    decode_sensor_airspeed,
    diff_pressure_for_airspeed,
    encode_msp_v2,
    encode_sensor_airspeed,
)


def crc_bitwise(data: bytes) -> int:
    """Reference CRC-8/DVB-S2, bit by bit as in msp_serial.c crc8_dvb_s2()."""
    crc = 0
    for a in data:
        crc ^= a
        for _ in range(8):
            crc = ((crc << 1) ^ 0xD5) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def test_crc8_dvb_s2_check_value_and_reference():
    assert crc8_dvb_s2(b"123456789") == 0xBC  # the catalogued check value
    assert crc8_dvb_s2(b"") == 0
    blob = bytes(range(256)) * 3
    assert crc8_dvb_s2(blob) == crc_bitwise(blob)
    assert crc8_dvb_s2(b"6789", crc8_dvb_s2(b"12345")) == 0xBC  # incremental


def test_sensor_airspeed_known_frame():
    # instance 0, time 1000 ms, 100.0 Pa, 25.00 degC:
    #   '$' 'X' '<' | flag 00 | function 06 1f (0x1F06 LE) | size 0b 00 (11)
    #   payload: 00 | e8 03 00 00 | 00 00 c8 42 (100.0f) | c4 09 (2500)
    #   crc over flag..payload = 0xa5
    expected = bytes.fromhex("24583c00061f0b0000e80300000000c842c409a5")
    frame = encode_sensor_airspeed(100.0, 25.0, 1000)
    assert frame == expected
    assert crc_bitwise(expected[3:-1]) == expected[-1]
    assert struct.unpack("<f", bytes.fromhex("0000c842"))[0] == 100.0
    f = decode_msp_v2(frame)
    assert (f.direction, f.flag, f.function) == (b"<", 0, MSP2_SENSOR_AIRSPEED)
    s = decode_sensor_airspeed(f.payload)
    assert (s.instance, s.time_ms, s.diff_pressure_pa, s.temperature_c) == (0, 1000, 100.0, 25.0)


def test_sensor_airspeed_edges():
    frame = encode_sensor_airspeed(-3.5, None, 2**32 + 5, 1)
    s = decode_sensor_airspeed(decode_msp_v2(frame).payload)
    assert s.instance == 1 and s.time_ms == 5  # time wraps at 2^32
    assert s.diff_pressure_pa == -3.5  # negative allowed (ArduPilot handles tube order)
    assert s.temperature_c is None  # sent as INT16_MIN
    frame = encode_sensor_airspeed(0.0, float("nan"), 0)
    assert frame[-3:-1] == struct.pack("<h", -32768)
    hot = decode_sensor_airspeed(decode_msp_v2(encode_sensor_airspeed(1.0, 500.0, 0)).payload)
    assert hot.temperature_c == 327.67  # clamped to int16
    with pytest.raises(ValueError):
        encode_sensor_airspeed(float("inf"), 20.0, 0)
    with pytest.raises(MspError):
        decode_sensor_airspeed(b"\x00" * 10)


def test_diff_pressure_for_airspeed_round_trips_through_the_receivers_formula():
    for v in (0.0, 9.7, 21.4, 35.0):
        for ratio in (IDEAL_RATIO, ARDUPILOT_DEFAULT_RATIO):
            dp = diff_pressure_for_airspeed(v, ratio)
            assert math.sqrt(dp * ratio) == pytest.approx(v)  # AP_Airspeed / INAV
    # INAV: v = sqrt(2 dp / 1.225): 20 m/s is 245 Pa
    assert diff_pressure_for_airspeed(20.0) == pytest.approx(245.0)


def test_msp_v2_generic_frames_and_errors():
    f = encode_msp_v2(0x1234, b"abc", flag=1, direction=b">")
    assert f[:3] == b"$X>" and f[3] == 1 and f[4:6] == b"\x34\x12" and f[6:8] == b"\x03\x00"
    assert decode_msp_v2(f).payload == b"abc"
    assert decode_msp_v2(encode_msp_v2(100)).payload == b""
    bad = bytearray(f)
    bad[-2] ^= 1
    with pytest.raises(MspError, match="CRC"):
        decode_msp_v2(bytes(bad))
    with pytest.raises(MspError):
        decode_msp_v2(b"$M<" + f[3:])  # MSPv1 header
    with pytest.raises(MspError):
        decode_msp_v2(f[:-1])
    with pytest.raises(ValueError):
        encode_msp_v2(0x10000)
    with pytest.raises(ValueError):
        encode_msp_v2(1, direction=b"?")


def test_msp_stream_parser_resyncs():
    frames = [encode_sensor_airspeed(float(i), 20.0, i * 100) for i in range(5)]
    bad = bytearray(frames[1])
    bad[10] ^= 0xFF
    stream = b"\x00\x24junk$" + frames[0] + bytes(bad) + b"".join(frames[2:]) + b"$"
    p = MspV2Parser()
    out = []
    for i in range(0, len(stream), 3):
        out += p.feed(stream[i : i + 3])
    got = [decode_sensor_airspeed(x.payload).diff_pressure_pa for x in out]
    assert got == [0.0, 2.0, 3.0, 4.0]
    assert p.bad_frames >= 1
