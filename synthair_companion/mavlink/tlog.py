"""Reading MAVLink telemetry logs (.tlog) robustly.

A tlog record is an 8-byte big-endian count of microseconds since the Unix epoch
followed by one raw MAVLink v1 or v2 frame (signed v2 frames carry 13 more bytes).
Bad frames are skipped and counted; when a record is damaged so that the next one
does not line up, the reader scans forward for the next plausible record (a
timestamp close to the last good one followed by a magic byte and a frame that
decodes). The record loop is ``tlog_kernel``; this module decodes what it finds, with
pymavlink or, for the offline hot path (``fast``), ``fastdecode.BatchDecoder``.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from synthair_companion.mavlink import tlog_kernel
from synthair_companion.mavlink.dialect import mavlink, new_parser
from synthair_companion.mavlink.fastdecode import BatchDecoder
from synthair_companion.mavlink.frame import frame_len, msg_id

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
    decode them with :mod:`fastdecode` tuple messages instead of pymavlink objects (an
    id the dialect does not know is then a bad frame). ``keep_unknown``: also yield the
    frames of ids the dialect does not know (pymavlink's ``MAVLink_unknown``)."""
    return _records(source, stats, keep_unknown, wanted_ids, fast, True)


def iter_tlog_messages(
    source: str | Path | bytes,
    stats: TlogStats | None = None,
    wanted_ids: frozenset[int] | None = None,
    fast: bool = False,
) -> Iterator[tuple[float, mavlink.MAVLink_message]]:
    """(record time [s], message) of :func:`iter_tlog` without building a TlogRecord."""
    return _records(source, stats, False, wanted_ids, fast, False)


def _records(
    source: str | Path | bytes,
    stats: TlogStats | None,
    keep_unknown: bool,
    wanted_ids: frozenset[int] | None,
    fast: bool,
    whole: bool,
) -> Iterator:
    """Each record to yield, with ``stats`` counted as far as the record loop has gone
    when it is yielded: a TlogRecord (``whole``) or (record time [s], message). The
    file is read at the first record asked for."""
    buf = _buffer(source)
    stats = stats if stats is not None else TlogStats()
    fast = fast and wanted_ids is not None
    scanned = ScannedLog(buf, wanted_ids, fast=fast)
    r0, b0, s0, k0 = stats.records, stats.bad_frames, stats.resyncs, stats.skipped_bytes
    by_type = stats.by_type
    # the fast decoder has no unknown messages (their frames are bad)
    skip_unknown = mavlink.MAVLink_unknown if not (fast or keep_unknown) else ()
    for _, us_l, msgs, pos_l, flen_l, cum in scanned.records():
        cum_l = cum.tolist()
        for j, msg in enumerate(msgs):
            if skip_unknown and isinstance(msg, skip_unknown):
                continue
            c = cum_l[j]
            stats.records, stats.bad_frames = r0 + c[0], b0 + c[1]
            stats.resyncs, stats.skipped_bytes = s0 + c[2], k0 + c[3]
            stats.messages += 1
            mtype = msg._type
            by_type[mtype] = by_type.get(mtype, 0) + 1
            if whole:
                pos = pos_l[j]
                yield TlogRecord(us_l[j] * 1e-6, msg, buf[pos + 8 : pos + 8 + flen_l[j]], pos)
            else:
                yield us_l[j] * 1e-6, msg
    r, b, s, k = scanned.totals()
    stats.records, stats.bad_frames = r0 + r, b0 + b
    stats.resyncs, stats.skipped_bytes = s0 + s, k0 + k


class ScannedLog:
    """The records of a tlog, found by the record loop (``tlog_kernel``) a chunk at a
    time, each chunk's messages decoded at once: with ``fast`` (and ``wanted_ids``) by
    ``fastdecode.BatchDecoder`` (numpy unpacks a chunk's frames of one type together),
    else by pymavlink. For the offline path, which reads a whole log and needs the
    statistics only at the end, :meth:`apply_stats` gives what the record loop counted.
    ``compiled``: run the loop compiled (numba), where it can run."""

    #: records scanned and decoded at once: numpy's calls amortised, bounded memory
    #: for long logs; the first chunk is smaller, so that the offline worker's first
    #: batch is ready at once (the filter process waits for it)
    CHUNK = 2048
    FIRST_CHUNK = 256

    def __init__(self, buf: bytes | bytearray, wanted_ids: frozenset[int] | None,
                 fast: bool = True, compiled: bool = tlog_kernel.HAVE_COMPILED):
        if fast and wanted_ids is None:
            raise ValueError("fast decoding needs wanted_ids")
        self.buf = buf
        self.fast = fast
        self.decoder = _batch_decoder(wanted_ids) if fast else None
        self._mav = None if fast else new_parser()
        size = max(tlog_kernel.ID_TABLE, max(wanted_ids or (0,)) + 1)
        if wanted_ids is None:
            wanted = np.ones(size, dtype=np.bool_)
        else:
            wanted = np.zeros(size, dtype=np.bool_)
            wanted[list(wanted_ids)] = True
        # fast: only the wanted ids the dialect knows are accepted; pymavlink decodes
        # every known id (its checksum checked) and an unknown one unchecked
        crc_extra = np.full(size, tlog_kernel.BAD if fast else tlog_kernel.NO_CRC,
                            dtype=np.int16)
        for mid, mcls in mavlink.mavlink_map.items():
            if mid < size and (not fast or wanted[mid]):
                crc_extra[mid] = mcls.crc_extra
        self._scanner = tlog_kernel.Scanner(
            buf, wanted, crc_extra, beyond_wanted=wanted_ids is None,
            beyond_extra=tlog_kernel.BAD if fast else tlog_kernel.NO_CRC,
            max_jump_us=_MAX_TS_JUMP_US, compiled=compiled)
        #: records per message id over the chunks before the latest, first seen first
        self._counted: dict[int, int] = {}
        #: the latest chunk: index of its first record, the counters before it, its
        #: message ids and cumulative counters
        self._latest = _Chunk(0, (0, 0, 0, 0), np.empty(0, dtype=np.int64),
                              np.empty((0, 4), dtype=np.int64))

    def chunks(self) -> Iterator[tuple[int, list[int], list, np.ndarray]]:
        """(index of the first record, timestamps [us], messages, cumulative counters
        per record) chunk by chunk, each scanned when asked for."""
        for start, us_l, msgs, _, _, cum in self.records():
            yield start, us_l, msgs, cum

    def records(self) -> Iterator[tuple[int, list[int], list, list[int], list[int],
                                        np.ndarray]]:
        """:meth:`chunks` with each record's offset and frame length too."""
        size = self.FIRST_CHUNK
        while True:
            us, fp, flen, ids, cum = self._next(size)
            size = self.CHUNK
            if not len(us):
                return
            pos_l = (fp - 8).tolist()
            flen_l = flen.tolist()
            if self.decoder is not None:
                msgs = self.decoder.decode(self.buf, fp, ids)
            else:
                buf, decode = self.buf, self._mav.decode
                msgs = [decode(bytearray(buf[p + 8 : p + 8 + f]))
                        for p, f in zip(pos_l, flen_l, strict=True)]
            yield self._latest.start, us.tolist(), msgs, pos_l, flen_l, cum

    def _next(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                     np.ndarray]:
        us, fp, flen, ids, cum = self._scanner.next(n)
        if len(us):
            last = self._latest
            _count(self._counted, last.ids)
            before = tuple(last.cum[-1].tolist()) if len(last.cum) else last.before
            self._latest = _Chunk(last.start + len(last.ids), before, ids, cum)
        return us, fp, flen, ids, cum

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
        and it asked for more at the end). Fast decoding only."""
        if self.decoder is None:
            raise ValueError("apply_stats counts the fast decoder's records")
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


def prepare_scan(wanted_ids: frozenset[int]) -> None:
    """Load the compiled record loop and build the batch decoder for these ids now
    (a process that forks workers does it once, and they start ready)."""
    ScannedLog(b"\x00" * 32, wanted_ids)._scanner.next(1)


_BATCH_DECODERS: dict[frozenset[int], BatchDecoder] = {}


def _batch_decoder(wanted_ids: frozenset[int]) -> BatchDecoder:
    """One ``BatchDecoder`` per set of ids and process (building its message classes
    and layouts takes a few milliseconds; they hold no state)."""
    dec = _BATCH_DECODERS.get(wanted_ids)
    if dec is None:
        dec = _BATCH_DECODERS[wanted_ids] = BatchDecoder(wanted_ids)
    return dec


@dataclass
class FrameScan:
    """The whole, checksum-verified records of a tlog in file order (:func:`scan_frames`),
    and what was skipped."""

    #: record offsets, record timestamps [us] and frame lengths, in file order
    offsets: list[int] = field(default_factory=list)
    us: list[int] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    #: whole frames of a known message id whose checksum is wrong
    bad_crc: int = 0
    #: whole frames of a message id the dialect does not know (no checksum to verify)
    unknown_id: int = 0
    #: bytes in no record (not a frame), and in how many places
    skipped_bytes: int = 0
    resyncs: int = 0

    @property
    def records(self) -> int:
        return len(self.offsets)


def scan_frames(source: str | Path | bytes) -> FrameScan:
    """Every record of a tlog whose frame is whole and has a right checksum, in file order
    and whatever its timestamp: a clock that jumps back, or forward by years, does not
    lose the records after it (the record loop's resynchronisation believes timestamps
    near the last good one only, so a region it skipped is scanned again from its own
    first good frame, until no region yields one). No message is decoded."""
    buf = _buffer(source)
    size = tlog_kernel.ID_TABLE
    wanted = np.ones(size, dtype=np.bool_)
    crc_extra = np.full(size, tlog_kernel.BAD, dtype=np.int16)
    for mid, mcls in mavlink.mavlink_map.items():
        if mid < size:
            crc_extra[mid] = mcls.crc_extra
    view = memoryview(buf)
    found: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    todo = [(0, len(buf))]
    out = FrameScan()
    while todo:
        a, b = todo.pop()
        scanner = tlog_kernel.Scanner(view[a:b], wanted, crc_extra, beyond_wanted=True,
                                      beyond_extra=tlog_kernel.BAD,
                                      max_jump_us=_MAX_TS_JUMP_US)
        parts = []
        while not scanner.done:
            us, fp, flen, _, _ = scanner.next(1 << 16)
            if len(us):
                parts.append((us, fp - 8 + a, flen))
        if not parts:
            _count_unframed(buf, a, b, out)
            continue
        found.extend(parts)
        # the regions between the records found are scanned again on their own
        prev = a
        for pos, flen in zip(np.concatenate([p[1] for p in parts]).tolist(),
                             np.concatenate([p[2] for p in parts]).tolist(), strict=True):
            if pos > prev:
                todo.append((prev, pos))
            prev = pos + 8 + flen
        if prev < b:
            todo.append((prev, b))
    if found:
        us = np.concatenate([f[0] for f in found])
        pos = np.concatenate([f[1] for f in found])
        flen = np.concatenate([f[2] for f in found])
        order = np.argsort(pos, kind="stable")
        out.us, out.offsets, out.lengths = (us[order].tolist(), pos[order].tolist(),
                                            flen[order].tolist())
    return out


def _count_unframed(buf: bytes | bytearray, a: int, b: int, out: FrameScan) -> None:
    """Count ``buf[a:b]``, which holds no good frame: the whole frames it starts with
    (each after an 8-byte timestamp) as bad checksums or unknown ids, the rest as
    skipped bytes."""
    while a + 8 < b:
        flen = frame_len(buf, a + 8, b)
        if flen < 0:
            break
        if msg_id(buf, a + 8) in mavlink.mavlink_map:
            out.bad_crc += 1
        else:
            out.unknown_id += 1
        a += 8 + flen
    if a < b:
        out.skipped_bytes += b - a
        out.resyncs += 1


def _buffer(source: str | Path | bytes) -> bytes | bytearray:
    return source if isinstance(source, bytes | bytearray) else Path(source).read_bytes()


def write_record(fh, rx_s: float, frame: bytes) -> None:
    """Append one tlog record."""
    fh.write(_TS.pack(int(round(rx_s * 1e6))))
    fh.write(frame)
