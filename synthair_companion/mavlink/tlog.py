"""Reading MAVLink telemetry logs (.tlog) robustly.

A tlog record is an 8-byte big-endian count of microseconds since the Unix epoch
followed by one raw MAVLink v1 or v2 frame (signed v2 frames carry 13 more bytes).
Bad frames are skipped and counted; when a record is damaged so that the next one
does not line up, the reader scans forward for the next plausible record (a
timestamp close to the last good one followed by a magic byte and a frame that
decodes).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from synthair_companion.mavlink.dialect import frame_length, mavlink, new_parser

_TS = struct.Struct(">Q")
#: A record timestamp further than this from the previous good one is not believed
#: while resynchronising [us] (one hour: logs have gaps, but not of years).
_MAX_TS_JUMP_US = 3_600 * 1_000_000


@dataclass
class TlogStats:
    records: int = 0
    messages: int = 0
    bad_frames: int = 0
    resyncs: int = 0
    skipped_bytes: int = 0
    by_type: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class TlogRecord:
    rx_s: float
    msg: mavlink.MAVLink_message
    raw: bytes
    offset: int


def _plausible(buf: bytes, pos: int, last_us: int | None) -> bool:
    if pos + 8 + 3 > len(buf):
        return False
    (us,) = _TS.unpack_from(buf, pos)
    if last_us is not None and abs(us - last_us) > _MAX_TS_JUMP_US:
        return False
    return frame_length(buf, pos + 8) is not None


def _msgid(buf: bytes, pos: int) -> int:
    if buf[pos] == 0xFD:
        return buf[pos + 7] | (buf[pos + 8] << 8) | (buf[pos + 9] << 16)
    return buf[pos + 5]


def iter_tlog(
    source: str | Path | bytes,
    stats: TlogStats | None = None,
    keep_unknown: bool = False,
    wanted_ids: frozenset[int] | None = None,
    fast: bool = False,
) -> Iterator[TlogRecord]:
    """Yield every decodable record of a tlog in file order.

    ``wanted_ids``: decode only these message ids (decoding is most of the cost; the
    pipeline needs about a third of what ArduPilot sends). Frames skipped this way are
    stepped over by their length without a CRC check. ``fast`` (with ``wanted_ids``):
    decode them with :mod:`fastdecode` light messages instead of pymavlink objects.
    """
    fastdec = None
    if fast and wanted_ids is not None:
        from synthair_companion.mavlink.fastdecode import FastDecoder

        fastdec = FastDecoder(wanted_ids)
    buf = source if isinstance(source, bytes | bytearray) else Path(source).read_bytes()
    stats = stats if stats is not None else TlogStats()
    mav = new_parser()
    pos, n = 0, len(buf)
    last_us: int | None = None
    by_type = stats.by_type
    while pos + 8 < n:
        (us,) = _TS.unpack_from(buf, pos)
        flen = frame_length(buf, pos + 8)
        ok_ts = last_us is None or abs(us - last_us) <= _MAX_TS_JUMP_US
        msg = None
        if flen is not None and ok_ts and wanted_ids is not None:
            if flen >= 8 and _msgid(buf, pos + 8) not in wanted_ids:
                nxt = pos + 8 + flen
                if nxt + 8 >= n or _plausible(buf, nxt, us):
                    stats.records += 1
                    last_us = us
                    pos = nxt
                    continue
        if flen is not None and ok_ts:
            raw = buf[pos + 8 : pos + 8 + flen]
            if fastdec is not None:
                msg = fastdec.decode(raw)
            else:
                try:
                    msg = mav.decode(bytearray(raw))
                except (mavlink.MAVError, struct.error, IndexError, ValueError):
                    msg = None
        if msg is None:
            stats.bad_frames += 1
            # Does the next record line up after this damaged frame? Then skip just it.
            nxt = pos + 8 + flen if (flen is not None and ok_ts) else None
            if nxt is not None and (nxt + 8 >= n or _plausible(buf, nxt, last_us)):
                pos = nxt
                continue
            # Otherwise scan for the next plausible record.
            stats.resyncs += 1
            q = pos + 1
            while q + 8 < n and not _plausible(buf, q, last_us):
                q += 1
            stats.skipped_bytes += q - pos
            pos = q
            continue
        stats.records += 1
        last_us = us
        pos += 8 + flen
        mtype = msg.get_type()
        if mtype == "UNKNOWN" or (fastdec is None and isinstance(msg, mavlink.MAVLink_unknown)):
            if not keep_unknown:
                continue
        stats.messages += 1
        by_type[mtype] = by_type.get(mtype, 0) + 1
        yield TlogRecord(us * 1e-6, msg, raw, pos - 8 - flen)


def write_record(fh, rx_s: float, frame: bytes) -> None:
    """Append one tlog record."""
    fh.write(_TS.pack(int(round(rx_s * 1e6))))
    fh.write(frame)
