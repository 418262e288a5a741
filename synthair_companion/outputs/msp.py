"""MSPv2 framing and the ``MSP2_SENSOR_AIRSPEED`` message (sans-I/O).

Feeding an autopilot that has no MAVLink airspeed input: ArduPilot ``ARSPD_TYPE=14``
(MSP backend, ``AP_Airspeed_MSP``) and INAV read MSP2 sensor messages on a serial port
set to the MSP protocol (ArduPilot ``SERIALn_PROTOCOL=32``).

MSPv2 native frame (betaflight/INAV ``msp_serial.c``, ArduPilot ``AP_MSP/msp.cpp``)::

    '$' 'X' '<'  flag:u8  function:u16le  size:u16le  payload[size]  crc:u8

``'<'`` is a request/command *to* the flight controller (what a sensor sends; the
reply direction is ``'>'`` and ``'!'`` an error). ``crc`` is CRC-8/DVB-S2 (polynomial
0xD5, init 0, no reflection, no final xor) over flag, function, size and payload.
ArduPilot's parser accepts only ``'$X<'`` for native MSPv2 and ignores the flag for
sensor messages (INAV senders use 0).

``MSP2_SENSOR_AIRSPEED`` = 0x1F06, payload 11 bytes, little endian, packed
(``MSP::msp_airspeed_data_message_t``)::

    instance:u8  time_ms:u32  pressure:float (differential pressure [Pa])  temp:i16 [cdegC]

ArduPilot reads ``instance`` 0 only (``AP_Airspeed_MSP`` is built with msp_instance
0; instances above 1 are dropped), ignores ``time_ms``, averages the pressures received
between its reads and treats ``temp == INT16_MIN`` as "no temperature". It then
computes airspeed = sqrt(pressure * ``ARSPD_RATIO``) after subtracting the offset
it calibrates at boot, so: set ``ARSPD_SKIP_CAL=1``/``ARSPD_OFFSET=0`` and compute the
pressure with the autopilot's ratio (:func:`diff_pressure_for_airspeed`).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import NamedTuple

MSP2_SENSOR_AIRSPEED = 0x1F06
#: Sensor messages of the same family (INAV msp_protocol_v2_sensor.h), for reference.
MSP2_SENSOR_RANGEFINDER = 0x1F01
MSP2_SENSOR_OPTIC_FLOW = 0x1F02
MSP2_SENSOR_GPS = 0x1F03
MSP2_SENSOR_COMPASS = 0x1F04
MSP2_SENSOR_BAROMETER = 0x1F05

DIRECTION_REQUEST = b"<"
DIRECTION_RESPONSE = b">"
DIRECTION_ERROR = b"!"

#: ``temp`` value meaning "no temperature" (ArduPilot AP_Airspeed_MSP).
TEMPERATURE_INVALID = -32768
#: Sea-level standard density [kg/m^3] (ISA), INAV's pitot conversion constant.
RHO_SEA_LEVEL = 1.225
#: Ideal incompressible ratio airspeed^2 / dp = 2 / rho0 [m^2/s^2/Pa] (INAV convention).
IDEAL_RATIO = 2.0 / RHO_SEA_LEVEL
#: ArduPilot's ARSPD_RATIO default (calibrated pitot correction).
ARDUPILOT_DEFAULT_RATIO = 1.9936
#: Largest payload we build or accept (MSPv2 allows 65535; sensor messages are tiny).
MAX_PAYLOAD = 4096

_HDR = struct.Struct("<BHH")
_AIRSPEED = struct.Struct("<BIfh")


def _crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        crc = i
        for _ in range(8):
            crc = ((crc << 1) ^ 0xD5) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc8_dvb_s2(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-8/DVB-S2 (poly 0xD5, init 0): ``crc8_dvb_s2(b"123456789") == 0xBC``."""
    for b in bytes(data):
        crc = _CRC_TABLE[crc ^ b]
    return crc


class MspError(ValueError):
    """A frame that is not a valid MSPv2 frame."""


class MspFrame(NamedTuple):
    direction: bytes  #: b"<", b">" or b"!"
    flag: int
    function: int
    payload: bytes


def encode_msp_v2(
    function: int, payload: bytes = b"", flag: int = 0, direction: bytes = DIRECTION_REQUEST
) -> bytes:
    """One MSPv2 native frame."""
    if direction not in (DIRECTION_REQUEST, DIRECTION_RESPONSE, DIRECTION_ERROR):
        raise ValueError(f"direction must be '<', '>' or '!': {direction!r}")
    if not 0 <= function <= 0xFFFF or not 0 <= flag <= 0xFF:
        raise ValueError("function must fit u16 and flag u8")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload larger than {MAX_PAYLOAD} bytes")
    body = _HDR.pack(flag, function, len(payload)) + bytes(payload)
    return b"$X" + direction + body + bytes([crc8_dvb_s2(body)])


def decode_msp_v2(frame: bytes) -> MspFrame:
    """Decode exactly one MSPv2 native frame; raises :class:`MspError`."""
    if len(frame) < 9 or frame[:2] != b"$X":
        raise MspError("not an MSPv2 frame ($X...)")
    direction = frame[2:3]
    if direction not in (DIRECTION_REQUEST, DIRECTION_RESPONSE, DIRECTION_ERROR):
        raise MspError(f"bad direction byte {direction!r}")
    flag, function, size = _HDR.unpack_from(frame, 3)
    if len(frame) != 9 + size:
        raise MspError(f"length {len(frame)} does not match payload size {size}")
    body = frame[3 : 8 + size]
    if crc8_dvb_s2(body) != frame[-1]:
        raise MspError("CRC mismatch")
    return MspFrame(direction, flag, function, bytes(frame[8 : 8 + size]))


class MspV2Parser:
    """Byte-stream parser for MSPv2 native frames (garbage and bad CRCs skipped)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.bad_frames = 0

    def feed(self, data: bytes) -> list[MspFrame]:
        buf = self._buf
        buf += data
        out: list[MspFrame] = []
        pos = 0
        while True:
            start = buf.find(b"$X", pos)
            if start < 0:
                pos = max(pos, len(buf) - 1) if buf[-1:] == b"$" else len(buf)
                break
            if len(buf) - start < 8:
                pos = start
                break
            size = buf[start + 6] | (buf[start + 7] << 8)
            if buf[start + 2 : start + 3] not in (b"<", b">", b"!") or size > MAX_PAYLOAD:
                self.bad_frames += 1
                pos = start + 1
                continue
            end = start + 9 + size
            if len(buf) < end:
                pos = start
                break
            try:
                out.append(decode_msp_v2(bytes(buf[start:end])))
                pos = end
            except MspError:
                self.bad_frames += 1
                pos = start + 1
        del buf[:pos]
        return out


@dataclass(frozen=True)
class SensorAirspeed:
    instance: int
    time_ms: int
    diff_pressure_pa: float
    temperature_c: float | None


def diff_pressure_for_airspeed(airspeed_mps: float, ratio: float = IDEAL_RATIO) -> float:
    """Differential pressure [Pa] that a receiver using ``airspeed = sqrt(dp * ratio)``
    turns back into ``airspeed_mps``: ``dp = v^2 / ratio``. ``ratio`` = 2/rho0 (INAV,
    default) or the autopilot's ``ARSPD_RATIO`` (ArduPilot, default 1.9936). The
    airspeed is then an equivalent airspeed (the receiver's EAS2TAS makes it TAS)."""
    if not math.isfinite(airspeed_mps) or ratio <= 0:
        raise ValueError("airspeed must be finite and ratio positive")
    return airspeed_mps * airspeed_mps / ratio


def encode_sensor_airspeed_payload(
    diff_pressure_pa: float, temperature_c: float | None, time_ms: int, instance: int = 0
) -> bytes:
    if not math.isfinite(diff_pressure_pa):
        raise ValueError("differential pressure must be finite")
    if temperature_c is None or not math.isfinite(temperature_c):
        temp = TEMPERATURE_INVALID
    else:
        temp = max(-32767, min(32767, int(round(temperature_c * 100.0))))
    return _AIRSPEED.pack(int(instance) & 0xFF, int(time_ms) & 0xFFFFFFFF, diff_pressure_pa, temp)


def encode_sensor_airspeed(
    diff_pressure_pa: float, temperature_c: float | None, time_ms: int, instance: int = 0
) -> bytes:
    """A complete ``$X<`` MSP2_SENSOR_AIRSPEED frame (20 bytes). ``temperature_c``
    None sends INT16_MIN ("no temperature"); ``time_ms`` wraps at 2^32."""
    payload = encode_sensor_airspeed_payload(diff_pressure_pa, temperature_c, time_ms, instance)
    return encode_msp_v2(MSP2_SENSOR_AIRSPEED, payload)


def decode_sensor_airspeed(payload: bytes) -> SensorAirspeed:
    if len(payload) != _AIRSPEED.size:
        raise MspError(f"MSP2_SENSOR_AIRSPEED payload must be 11 bytes, got {len(payload)}")
    instance, time_ms, pressure, temp = _AIRSPEED.unpack(payload)
    return SensorAirspeed(
        instance, time_ms, pressure, None if temp == TEMPERATURE_INVALID else temp / 100.0
    )
