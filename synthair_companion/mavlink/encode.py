"""Our outgoing MAVLink messages, sans-I/O: identity and field constants, message
construction (STATUSTEXT chunking included) and per-link packing.

Nothing here opens a socket or reads the clock: every time comes from the caller (the
pipeline's step timestamps, seconds since the Unix epoch on the input's time base).

Identity (design.md, integration_notes.md): a companion computer speaks as the
*vehicle's* system id with component 191 (``MAV_COMP_ID_ONBOARD_COMPUTER``), and sends
HEARTBEAT at 1 Hz with type 18 (``MAV_TYPE_ONBOARD_CONTROLLER``) and autopilot 8
(``MAV_AUTOPILOT_INVALID``), as MAVROS/mavlink-router companions and ArduPilot's own
companion examples do.

- :class:`OutputEncoder` builds ``pymavlink`` message *objects* (HEARTBEAT, AIRSPEED,
  NAMED_VALUE_FLOAT, WIND_COV, STATUSTEXT chunks, stream requests). It keeps the only
  state a message needs: the boot reference for ``time_boot_ms`` and the STATUSTEXT
  chunk id counter.
- :class:`MavlinkPacker` turns a message into wire bytes with *its own* sequence number
  (``msg.pack(mav)`` does not advance ``mav.seq``; the packer does) and, if a key is
  set, a MAVLink2 signature. One packer per link: sequence numbers are per link, so a
  receiver's packet-loss count is right on each link (MAVLink "Packet Loss Detection").
- :func:`repack` re-encodes a received message (fields changed) into a frame with the
  header of the original one, with a fresh CRC (the tlog fault injector).

When each output is sent is decided in :mod:`synthair_companion.outputs.mavlink_out`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable
from enum import IntEnum

from synthair_companion.mavlink.dialect import MAGIC_V1, MAGIC_V2, mavlink, new_parser
from synthair_companion.mavlink.frame import IFLAG_SIGNED, header_len
from synthair_companion.mavlink.signing import signing_timestamp

# --- identity and field constants ---------------------------------------------------

#: MAV_COMP_ID_ONBOARD_COMPUTER: the component id of a companion computer.
MAV_COMP_ID_ONBOARD_COMPUTER = 191
#: HEARTBEAT.type for a companion: MAV_TYPE_ONBOARD_CONTROLLER.
MAV_TYPE_ONBOARD_CONTROLLER = 18
#: HEARTBEAT.autopilot for a component that is not an autopilot: MAV_AUTOPILOT_INVALID.
MAV_AUTOPILOT_INVALID = 8
#: HEARTBEAT.system_status: MAV_STATE_ACTIVE (4), MAV_STATE_STANDBY (3), CRITICAL (5).
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5
#: AIRSPEED.flags (AIRSPEED_SENSOR_FLAGS): 1 UNHEALTHY, 2 USING.
AIRSPEED_SENSOR_UNHEALTHY = 1
AIRSPEED_SENSOR_USING = 2
#: An int16 temperature field that is not known (INT16_MAX, the convention of
#: BATTERY_STATUS.temperature and ESC_STATUS-like messages).
TEMPERATURE_UNKNOWN_CDEGC = 32767

#: NAMED_VALUE_FLOAT names (char[10]) that the daemon sends (design.md contract).
NVF_SYN_ASPD = "SYN_ASPD"  #: synthetic airspeed [m/s]; NaN while the estimate is invalid
NVF_SYN_ASIG = "SYN_ASIG"  #: its 1-sigma [m/s]
NVF_PITOT_RES = "PITOT_RES"  #: pitot residual, measured minus synthetic [m/s]
#: Pitot fault flag for tools/ardupilot/synthair_airspeed.lua: 1.0 while our monitor
#: reports the pitot failed, 0.0 otherwise; sent with SYN_ASPD at the airspeed rate.
NVF_PITOT_FLT = "PITOT_FLT"

#: STATUSTEXT.text is char[50]; longer texts go in MAVLink2 chunks.
STATUSTEXT_LEN = 50
#: Texts longer than this many chunks are cut (a GCS shows the start, which carries
#: the reason; 4 chunks = 200 characters is more than any of ours).
STATUSTEXT_MAX_CHUNKS = 4


class Severity(IntEnum):
    """MAV_SEVERITY (RFC 5424 levels). Consequence-based use in this project:
    pitot failure CRITICAL, a degraded sensor WARNING, recovery NOTICE."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7



# --- packing ------------------------------------------------------------------------


class MavlinkPacker:
    """Packs messages into MAVLink2 frames for one link: own ``seq``, own signing state.

    ``secret_key``: 32-byte MAVLink2 signing key; when set every frame is signed with
    ``link_id`` and a timestamp that never goes back (max of the last one + 1 and
    ``signing_clock()`` if given; pymavlink alone only adds 1 per frame, which would
    let the timestamp fall behind real time and be rejected by receivers as stale).
    """

    def __init__(
        self,
        src_system: int,
        src_component: int = MAV_COMP_ID_ONBOARD_COMPUTER,
        *,
        secret_key: bytes | None = None,
        link_id: int = 0,
        signing_clock: Callable[[], float] | None = None,
    ) -> None:
        self._mav = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self._signing_clock = signing_clock
        if secret_key is not None:
            if len(secret_key) != 32:
                raise ValueError("MAVLink2 signing key must be 32 bytes")
            self._mav.signing.secret_key = bytes(secret_key)
            self._mav.signing.link_id = int(link_id) & 0xFF
            self._mav.signing.sign_outgoing = True
            if signing_clock is not None:
                self._mav.signing.timestamp = signing_timestamp(signing_clock())
        self.frames = 0

    @property
    def src_system(self) -> int:
        return self._mav.srcSystem

    @src_system.setter
    def src_system(self, value: int) -> None:
        self._mav.srcSystem = int(value)

    @property
    def src_component(self) -> int:
        return self._mav.srcComponent

    @src_component.setter
    def src_component(self, value: int) -> None:
        self._mav.srcComponent = int(value)

    @property
    def seq(self) -> int:
        """Sequence number the next frame will carry (0-255, wraps)."""
        return self._mav.seq

    @property
    def signing(self) -> bool:
        return self._mav.signing.sign_outgoing

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """Wire bytes of ``msg`` from this link's identity; advances ``seq``."""
        mav = self._mav
        if mav.signing.sign_outgoing and self._signing_clock is not None:
            now = signing_timestamp(self._signing_clock())
            if now > mav.signing.timestamp:
                mav.signing.timestamp = now
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        self.frames += 1
        return buf

    def pack_all(self, msgs: Iterable[mavlink.MAVLink_message]) -> list[bytes]:
        return [self.pack(m) for m in msgs]


def repack(msg: mavlink.MAVLink_message, raw: bytes) -> bytes:
    """Re-encode ``msg`` (fields possibly changed) into a frame with the header of
    ``raw``: same version, flags, sequence, system and component, fresh CRC."""
    packer = new_parser()
    full = msg.pack(packer)  # MAVLink 2, trailing zeros stripped
    start = header_len(full, 0)
    payload = bytes(full[start : start + full[1]]).ljust(msg.unpacker.size, b"\x00")
    if raw[0] == MAGIC_V1:
        payload = payload[: raw[1]]
        header = bytes((MAGIC_V1, len(payload))) + bytes(raw[2 : header_len(raw, 0)])
    elif raw[0] == MAGIC_V2:
        n = len(payload)
        while n > 1 and payload[n - 1] == 0:
            n -= 1
        payload = payload[:n]
        header = bytes((MAGIC_V2, n)) + bytes(raw[2 : header_len(raw, 0)])
    else:  # pragma: no cover - iter_tlog yields framed records only
        raise ValueError("not a MAVLink frame")
    crc = mavlink.x25crc(header[1:] + payload)
    crc.accumulate(struct.pack("B", msg.crc_extra))
    return header + payload + struct.pack("<H", crc.crc)


def is_signed(raw: bytes) -> bool:
    """Whether the frame ``raw`` is a signed MAVLink 2 frame."""
    return raw[0] == MAGIC_V2 and bool(raw[2] & IFLAG_SIGNED)


# --- message construction -----------------------------------------------------------


def _name10(name: str) -> bytes:
    b = name.encode("ascii")
    if not 0 < len(b) <= 10:
        raise ValueError(f"NAMED_VALUE_FLOAT name must be 1-10 ASCII characters: {name!r}")
    return b


def _f32(x: float | None) -> float:
    """A value for a float field: None becomes NaN (the MAVLink 'unknown')."""
    return float("nan") if x is None else float(x)


def _ascii_text(text: str) -> bytes:
    """STATUSTEXT carries char[]: ASCII, no NUL (a NUL ends a chunked text)."""
    return text.replace("\x00", " ").encode("ascii", errors="replace")


class OutputEncoder:
    """Builds our outgoing messages as pymavlink objects (pack them with a
    :class:`MavlinkPacker` per link).

    ``boot_time_s``: the time that ``time_boot_ms`` fields count from; by default the
    first time passed to any method (the daemon's first step). ``time_boot_ms`` is
    "Timestamp (time since system boot)" of the *sending component*, i.e. us.
    """

    def __init__(self, boot_time_s: float | None = None, airspeed_sensor_id: int = 0) -> None:
        self.boot_time_s = boot_time_s
        self.airspeed_sensor_id = int(airspeed_sensor_id)
        self._statustext_id = 0
        self._m = mavlink.MAVLink(None)  # only for its *_encode helpers

    def time_boot_ms(self, t_s: float) -> int:
        if self.boot_time_s is None:
            self.boot_time_s = t_s
        return int(max(0.0, t_s - self.boot_time_s) * 1000.0) & 0xFFFFFFFF

    def heartbeat(self, system_status: int = MAV_STATE_ACTIVE) -> mavlink.MAVLink_message:
        """HEARTBEAT (0): type ONBOARD_CONTROLLER (18), autopilot INVALID (8),
        base_mode 0, custom_mode 0 (a companion has no flight modes), and
        ``system_status`` (MAV_STATE, default ACTIVE)."""
        return self._m.heartbeat_encode(
            MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, int(system_status), 3
        )

    def airspeed(
        self,
        airspeed_mps: float,
        valid: bool,
        *,
        temperature_c: float | None = None,
        raw_press_hpa: float | None = None,
        using: bool = False,
    ) -> mavlink.MAVLink_message:
        """AIRSPEED (295, common): ``id`` = ``airspeed_sensor_id``, ``airspeed`` [m/s]
        (the XML says calibrated airspeed; we send the synthetic estimate, which below a
        few hundred metres differs from CAS by the EAS2TAS factor, a few per cent),
        ``temperature`` [cdegC] (INT16_MAX if unknown), ``raw_press`` [hPa] (NaN: a
        synthetic sensor measures no pressure), ``flags``: UNHEALTHY (1) when the estimate
        is not valid, USING (2) if the caller knows the autopilot uses it."""
        flags = 0 if valid else AIRSPEED_SENSOR_UNHEALTHY
        if using:
            flags |= AIRSPEED_SENSOR_USING
        if temperature_c is None or not math.isfinite(temperature_c):
            temp = TEMPERATURE_UNKNOWN_CDEGC
        else:
            temp = max(-32768, min(32766, int(round(temperature_c * 100.0))))
        return self._m.airspeed_encode(
            self.airspeed_sensor_id, _f32(airspeed_mps), temp, _f32(raw_press_hpa), flags
        )

    def named_value_float(self, name: str, value: float | None, t_s: float):
        """NAMED_VALUE_FLOAT (251): ``time_boot_ms`` since our boot, ``name`` char[10],
        ``value`` (None is sent as NaN)."""
        return self._m.named_value_float_encode(self.time_boot_ms(t_s), _name10(name), _f32(value))

    def wind_cov(
        self,
        t_s: float,
        wind_ned_mps: tuple[float, float, float],
        var_ned_m2s2: tuple[float, float, float] | None,
        wind_alt_m: float | None = None,
    ) -> mavlink.MAVLink_message:
        """WIND_COV (231): ``time_usec`` Unix epoch [us] of the step, ``wind_x/y/z`` the
        wind (air mass velocity) NED [m/s].

        Variance fields: the current XML calls ``var_horiz``/``var_vert`` "variability,
        1-STD [m/s]" and adds ``horiz_accuracy``/``vert_accuracy`` "1-STD accuracy
        [m/s]". PX4, the one autopilot that sends WIND_COV, puts the *estimate's
        variance* in them: ``var_horiz = var_N + var_E``, and 0 accuracies. We follow
        PX4 for ``var_horiz = var_N + var_E`` and ``var_vert = var_D`` [m^2/s^2] and also
        fill the accuracies with the matching 1-sigma, ``sqrt(var_horiz)`` and
        ``sqrt(var_vert)`` [m/s]. Unknown: NaN (variances) and 0 (accuracies, per XML)."""
        wn, we, wd = wind_ned_mps
        if var_ned_m2s2 is None:
            vh = vv = float("nan")
            ah = av = 0.0
        else:
            vn, ve, vd = (max(0.0, float(v)) for v in var_ned_m2s2)
            vh, vv = vn + ve, vd
            ah, av = math.sqrt(vh), math.sqrt(vv)
        return self._m.wind_cov_encode(
            int(round(t_s * 1e6)), _f32(wn), _f32(we), _f32(wd), vh, vv, _f32(wind_alt_m), ah, av
        )

    def airdata(
        self,
        t_s: float,
        airspeed_mps: float | None,
        sigma_mps: float | None,
        valid: bool,
        residual_mps: float | None,
        pitot_failed: bool,
        *,
        temperature_c: float | None = None,
        degraded: bool = False,
    ) -> list[mavlink.MAVLink_message]:
        """The set sent at the airspeed rate: AIRSPEED, then NAMED_VALUE_FLOAT
        ``SYN_ASPD`` (NaN while not valid, so a consumer cannot mistake it),
        ``SYN_ASIG``, ``PITOT_RES`` and ``PITOT_FLT`` (1.0/0.0). ``degraded``: the
        estimate is valid but coasts (GNSS lost): AIRSPEED is flagged UNHEALTHY,
        SYN_ASPD still carries it."""
        aspd = airspeed_mps if (valid and airspeed_mps is not None) else None
        return [
            self.airspeed(
                float("nan") if airspeed_mps is None else airspeed_mps,
                valid and airspeed_mps is not None and not degraded,
                temperature_c=temperature_c,
            ),
            self.named_value_float(NVF_SYN_ASPD, aspd, t_s),
            self.named_value_float(NVF_SYN_ASIG, sigma_mps, t_s),
            self.named_value_float(NVF_PITOT_RES, residual_mps, t_s),
            self.named_value_float(NVF_PITOT_FLT, 1.0 if pitot_failed else 0.0, t_s),
        ]

    def statustext(self, severity: int, text: str) -> list[mavlink.MAVLink_message]:
        """STATUSTEXT (253) chunks for ``text`` (ASCII; other characters become '?').

        Up to 50 bytes: one message with ``id`` 0 ("the only chunk, emit immediately"),
        exactly-50 included. Longer (MAVLink2 only): 50-byte chunks sharing one
        non-zero ``id`` (a counter 1..65535, so consecutive long texts never share one),
        ``chunk_seq`` from 0; a chunk shorter than 50 bytes (NUL padded) ends the text,
        so when the length is a multiple of 50 an empty final chunk is added. Receivers
        (MAVSDK's MavlinkStatustextHandler, QGC) reassemble by ``id`` and stop at the
        first chunk with a NUL. Texts beyond ``STATUSTEXT_MAX_CHUNKS`` chunks are cut
        (with '...' at the end)."""
        sev = int(severity)
        if not 0 <= sev <= 7:
            raise ValueError(f"severity must be 0..7: {severity}")
        data = _ascii_text(text)
        if len(data) <= STATUSTEXT_LEN:
            return [self._m.statustext_encode(sev, data, 0, 0)]
        limit = STATUSTEXT_LEN * STATUSTEXT_MAX_CHUNKS - 1  # room for the terminating NUL
        if len(data) > limit:
            data = data[: limit - 3] + b"..."
        self._statustext_id = self._statustext_id % 0xFFFF + 1
        chunks = [data[i : i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")
        return [
            self._m.statustext_encode(sev, chunk, self._statustext_id, seq)
            for seq, chunk in enumerate(chunks)
        ]

    def set_message_interval(
        self, target_system: int, target_component: int, message_id: int, rate_hz: float
    ) -> mavlink.MAVLink_message:
        """COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL (511): param1 message id, param2
        interval [us] (``rate_hz`` <= 0 disables: -1; rates are per link on ArduPilot)."""
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        return self._m.command_long_encode(
            target_system, target_component, 511, 0, float(message_id), interval_us, 0, 0, 0, 0, 0
        )

    def request_data_stream(
        self, target_system: int, target_component: int, stream_id: int, rate_hz: int,
        start: bool = True,
    ) -> mavlink.MAVLink_message:
        """REQUEST_DATA_STREAM (66), the legacy ArduPilot stream request (MAV_DATA_STREAM
        groups, rate in Hz), for firmware without MAV_CMD_SET_MESSAGE_INTERVAL."""
        return self._m.request_data_stream_encode(
            target_system, target_component, stream_id, int(rate_hz), 1 if start else 0
        )


__all__ = [
    "AIRSPEED_SENSOR_UNHEALTHY",
    "AIRSPEED_SENSOR_USING",
    "MAV_AUTOPILOT_INVALID",
    "MAV_COMP_ID_ONBOARD_COMPUTER",
    "MAV_STATE_ACTIVE",
    "MAV_STATE_CRITICAL",
    "MAV_STATE_STANDBY",
    "MAV_TYPE_ONBOARD_CONTROLLER",
    "MavlinkPacker",
    "NVF_PITOT_FLT",
    "NVF_PITOT_RES",
    "NVF_SYN_ASIG",
    "NVF_SYN_ASPD",
    "OutputEncoder",
    "STATUSTEXT_LEN",
    "STATUSTEXT_MAX_CHUNKS",
    "Severity",
]
