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

import numpy as np

from synthair_companion.mavlink import tlog_kernel
from synthair_companion.mavlink.dialect import (
    MAGIC_V1,
    MAGIC_V2,
    frame_length,
    mavlink,
    new_parser,
)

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
    buf = _buffer(source)
    for us, msg, pos, flen in _scan(buf, stats, keep_unknown, wanted_ids, fast):
        yield TlogRecord(us * 1e-6, msg, buf[pos + 8 : pos + 8 + flen], pos)


def iter_tlog_messages(
    source: str | Path | bytes,
    stats: TlogStats | None = None,
    wanted_ids: frozenset[int] | None = None,
    fast: bool = False,
) -> Iterator[tuple[float, mavlink.MAVLink_message]]:
    """(record time [s], message) of :func:`iter_tlog` without building a TlogRecord
    (the offline hot path reads nothing else). With ``fast`` and numba installed the
    record loop runs compiled (``tlog_kernel``), with the same records and statistics."""
    buf = _buffer(source)
    if fast and wanted_ids is not None and can_scan_compiled(wanted_ids):
        yield from _scan_compiled(buf, stats if stats is not None else TlogStats(), wanted_ids)
        return
    for us, msg, _, _ in _scan(buf, stats, False, wanted_ids, fast):
        yield us * 1e-6, msg


def _scan_compiled(
    buf: bytes | bytearray, stats: TlogStats, wanted_ids: frozenset[int]
) -> Iterator[tuple[float, mavlink.MAVLink_message]]:
    scanned = ScannedLog(buf, wanted_ids)
    r0, b0, s0, k0 = stats.records, stats.bad_frames, stats.resyncs, stats.skipped_bytes
    by_type = stats.by_type
    for _, us_l, msgs, cum in scanned.chunks():
        cum_l = cum.tolist()
        for j, msg in enumerate(msgs):
            # the counters as the Python loop has them when it yields this record
            c = cum_l[j]
            stats.records, stats.bad_frames = r0 + c[0], b0 + c[1]
            stats.resyncs, stats.skipped_bytes = s0 + c[2], k0 + c[3]
            stats.messages += 1
            mtype = msg._type
            by_type[mtype] = by_type.get(mtype, 0) + 1
            yield us_l[j] * 1e-6, msg
    r, b, s, k = scanned.totals()
    stats.records, stats.bad_frames = r0 + r, b0 + b
    stats.resyncs, stats.skipped_bytes = s0 + s, k0 + k


def can_scan_compiled(wanted_ids: frozenset[int]) -> bool:
    """Whether :class:`ScannedLog` can read these ids (numba installed, ids in table)."""
    return tlog_kernel.scan_kernel is not None and max(wanted_ids, default=0) < tlog_kernel.ID_TABLE


class ScannedLog:
    """The records of a tlog that ``_scan(..., fast=True)`` would yield, found by the
    compiled record loop (``tlog_kernel``) a chunk at a time, each chunk's messages
    decoded at once (``fastdecode.BatchDecoder``: numpy unpacks a chunk's frames of
    one type together). For the offline path, which reads a whole log and needs the
    statistics only at the end: :meth:`apply_stats` gives what the record loop would
    have counted."""

    #: records scanned and decoded at once: numpy's calls amortised, bounded memory
    #: for long logs; the first chunk is smaller, so that the offline worker's first
    #: batch is ready at once (the filter process waits for it)
    CHUNK = 2048
    FIRST_CHUNK = 256

    def __init__(self, buf: bytes | bytearray, wanted_ids: frozenset[int]):
        self.buf = buf
        self.decoder = _batch_decoder(wanted_ids)
        wanted = np.zeros(tlog_kernel.ID_TABLE, dtype=np.bool_)
        wanted[list(wanted_ids)] = True
        crc_extra = np.full(tlog_kernel.ID_TABLE, -1, dtype=np.int16)
        for mid, extra in self.decoder.crc_extras.items():
            crc_extra[mid] = extra
        self._scanner = tlog_kernel.Scanner(buf, wanted, crc_extra, _MAX_TS_JUMP_US)
        #: records per message id over the chunks before the latest, first seen first
        self._counted: dict[int, int] = {}
        #: the latest chunk: index of its first record, the counters before it, its
        #: message ids and cumulative counters
        self._latest = _Chunk(0, (0, 0, 0, 0), np.empty(0, dtype=np.int64),
                              np.empty((0, 4), dtype=np.int64))

    def chunks(self) -> Iterator[tuple[int, list[int], list, np.ndarray]]:
        """(index of the first record, timestamps [us], messages, cumulative counters
        per record) chunk by chunk, each scanned when asked for."""
        size = self.FIRST_CHUNK
        while True:
            us, fp, ids, cum = self._next(size)
            size = self.CHUNK
            if not len(us):
                return
            yield self._latest.start, us.tolist(), self.decoder.decode(self.buf, fp, ids), cum

    def _next(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        us, fp, ids, cum = self._scanner.next(n)
        if len(us):
            last = self._latest
            _count(self._counted, last.ids)
            before = tuple(last.cum[-1].tolist()) if len(last.cum) else last.before
            self._latest = _Chunk(last.start + len(last.ids), before, ids, cum)
        return us, fp, ids, cum

    def totals(self) -> tuple[int, int, int, int]:
        """(records, bad frames, resyncs, skipped bytes) of the whole buffer (scanned
        to its end if it is not yet)."""
        while not self._scanner.done:
            self._next(1 << 16)
        r, b, s, k = self._scanner.totals().tolist()
        return r, b, s, k

    def apply_stats(self, stats: TlogStats, n: int, exhausted: bool) -> None:
        """Add to ``stats`` what ``iter_tlog_messages`` counts when its consumer has
        taken ``n`` records, the last of them in the latest chunk (``exhausted``: all,
        and it asked for more at the end)."""
        if exhausted:
            r, b, s, k = self.totals()
        last = self._latest
        if not last.start <= n <= last.start + len(last.ids):
            raise ValueError(f"{n} records taken; the latest chunk holds records "
                             f"{last.start} to {last.start + len(last.ids)}")
        if not exhausted:
            r, b, s, k = last.cum[n - last.start - 1].tolist() if n > last.start else last.before
        stats.records += r
        stats.bad_frames += b
        stats.resyncs += s
        stats.skipped_bytes += k
        stats.messages += n
        counted = dict(self._counted)
        _count(counted, last.ids[: n - last.start])
        names = self.decoder.type_names
        by_type = stats.by_type
        for mid, count in counted.items():
            by_type[names[mid]] = by_type.get(names[mid], 0) + count


@dataclass(frozen=True)
class _Chunk:
    start: int
    before: tuple[int, int, int, int]
    ids: np.ndarray
    cum: np.ndarray


def _count(counted: dict[int, int], ids: np.ndarray) -> None:
    """Add the records per message id of ``ids`` to ``counted``, new ids in the order
    they first appear (the order ``TlogStats.by_type`` has them in)."""
    if len(ids):
        types, first, counts = np.unique(ids, return_index=True, return_counts=True)
        for i in np.argsort(first, kind="stable").tolist():
            mid = int(types[i])
            counted[mid] = counted.get(mid, 0) + int(counts[i])


def prepare_compiled(wanted_ids: frozenset[int]) -> None:
    """Load the compiled record loop and build the batch decoder for these ids now
    (a process that forks workers does it once, and they start ready)."""
    if can_scan_compiled(wanted_ids):
        ScannedLog(b"\x00" * 32, wanted_ids)._scanner.next(1)


_BATCH_DECODERS: dict[frozenset[int], object] = {}


def _batch_decoder(wanted_ids: frozenset[int]):
    """One ``BatchDecoder`` per set of ids and process (building its message classes
    and layouts takes a few milliseconds; they hold no state)."""
    from synthair_companion.mavlink.fastdecode import BatchDecoder

    dec = _BATCH_DECODERS.get(wanted_ids)
    if dec is None:
        dec = _BATCH_DECODERS[wanted_ids] = BatchDecoder(wanted_ids)
    return dec


def _buffer(source: str | Path | bytes) -> bytes | bytearray:
    return source if isinstance(source, bytes | bytearray) else Path(source).read_bytes()


def _scan(
    buf: bytes | bytearray,
    stats: TlogStats | None,
    keep_unknown: bool,
    wanted_ids: frozenset[int] | None,
    fast: bool,
) -> Iterator[tuple[int, mavlink.MAVLink_message, int, int]]:
    """The record loop: (timestamp [us], message, record offset, frame length).

    ``frame_length`` and the message id are inlined here (this runs for every record)."""
    fdecode = None
    if fast and wanted_ids is not None:
        from synthair_companion.mavlink.fastdecode import FastDecoder

        fdecode = FastDecoder(wanted_ids).decode
    stats = stats if stats is not None else TlogStats()
    mav = new_parser()
    unpack_ts = _TS.unpack_from
    pos, n = 0, len(buf)
    last_us: int | None = None
    by_type = stats.by_type
    while pos + 8 < n:
        (us,) = unpack_ts(buf, pos)
        fp = pos + 8
        flen = None  # frame_length(buf, fp), inlined
        if fp + 3 <= n:
            magic = buf[fp]
            if magic == MAGIC_V2:
                total = buf[fp + 1] + (25 if buf[fp + 2] & 0x01 else 12)
                if fp + total <= n:
                    flen = total
            elif magic == MAGIC_V1:
                total = buf[fp + 1] + 8
                if fp + total <= n:
                    flen = total
        ok_ts = last_us is None or abs(us - last_us) <= _MAX_TS_JUMP_US
        msg = None
        if flen is not None and ok_ts:
            if wanted_ids is not None and flen >= 8:
                mid = (buf[fp + 7] | (buf[fp + 8] << 8) | (buf[fp + 9] << 16)
                       if buf[fp] == MAGIC_V2 else buf[fp + 5])
                if mid not in wanted_ids:
                    nxt = fp + flen
                    if nxt + 8 >= n or _plausible(buf, nxt, us):
                        stats.records += 1
                        last_us = us
                        pos = nxt
                        continue
            raw = buf[fp : fp + flen]
            if fdecode is not None:
                msg = fdecode(raw)
            else:
                try:
                    msg = mav.decode(bytearray(raw))
                except (mavlink.MAVError, struct.error, IndexError, ValueError):
                    msg = None
        if msg is None:
            stats.bad_frames += 1
            # Does the next record line up after this damaged frame? Then skip just it.
            nxt = fp + flen if (flen is not None and ok_ts) else None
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
        start = pos
        pos = fp + flen
        mtype = msg.get_type()
        if mtype == "UNKNOWN" or (fdecode is None and isinstance(msg, mavlink.MAVLink_unknown)):
            if not keep_unknown:
                continue
        stats.messages += 1
        by_type[mtype] = by_type.get(mtype, 0) + 1
        yield us, msg, start, flen


def write_record(fh, rx_s: float, frame: bytes) -> None:
    """Append one tlog record."""
    fh.write(_TS.pack(int(round(rx_s * 1e6))))
    fh.write(frame)
