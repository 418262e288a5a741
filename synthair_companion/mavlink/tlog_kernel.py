"""The tlog record loop: one pass over a buffer finds the records to decode.

A tlog record is an 8-byte big-endian count of microseconds since the Unix epoch and one
MAVLink frame (the frame rules: ``mavlink/frame.py``). For each record the loop

- steps over a frame whose message id is not wanted by its length, without a checksum,
  if the next record lines up after it (or the buffer ends);
- accepts a wanted frame whose id has a CRC extra and whose checksum is right, or whose
  id the dialect does not know when the caller accepts those (pymavlink decodes an
  unknown id without a checksum);
- otherwise counts a bad frame: if the next record lines up after it, only that frame is
  lost; if not (its length is damaged), it resynchronises: it steps byte by byte to the
  next plausible record (a timestamp within ``max_jump`` of the last good record's, then
  a frame header whose length fits in the buffer), counting the bytes skipped.

The counters (records, bad frames, resyncs, skipped bytes) are kept per record found, so
a consumer that stops early sees what the loop had counted when it found its last record.

``scan_kernel`` is this loop compiled (ahead of time, or by numba's JIT: ``compiled.py``);
where neither runs, ``plain_scan_kernel``, the very same function, runs as plain Python
on a ``bytes`` buffer (docs/performance.md has what that costs).
"""

from __future__ import annotations

import types

import numpy as np

from synthair_companion.compiled import HAVE_COMPILED, compiled_helper, entry, njit
from synthair_companion.mavlink.frame import CRC_TABLE, crc_ok, frame_len, header_len, msg_id

#: the id tables' length: every id of the dialect is below it (larger wanted ids grow
#: the tables); an id at or past a table's end takes the ``beyond_*`` rule
ID_TABLE = 65536
#: ``crc_extra`` entries that are not a CRC extra: the frame is bad / accepted unchecked
BAD = -1
NO_CRC = -2

#: Resumable scan state (``state``, int64): where the next record starts, the last good
#: timestamp (high and low 32 bits) and whether there is one, the counters.
(ST_POS, ST_LAST_HI, ST_LAST_LO, ST_HAVE_LAST, ST_RECORDS, ST_BAD, ST_RESYNCS,
 ST_SKIPPED) = range(8)
N_STATE = 8
#: the largest ``max_jump`` [us] the halves comparison of ``_near`` is exact for
MAX_JUMP_LIMIT = (1 << 32) - 1


def _u32(buf, p: int) -> int:
    """The big-endian 32-bit word at ``buf[p]`` (a timestamp is two of them)."""
    return ((int(buf[p]) << 24) | (int(buf[p + 1]) << 16) | (int(buf[p + 2]) << 8)
            | int(buf[p + 3]))


def _near(hi: int, lo: int, last_hi: int, last_lo: int, have_last: bool,
          max_jump: int) -> bool:
    """|timestamp - last| <= max_jump, on the 32-bit halves (exact in int64 for any
    8 bytes, as ``max_jump`` < 2**32: halves further apart than 1 differ by more)."""
    if not have_last:
        return True
    dh = hi - last_hi
    if dh > 1 or dh < -1:
        return False
    d = dh * 4294967296 + (lo - last_lo)
    return -max_jump <= d <= max_jump


def _plausible_at(buf, pos: int, n: int, last_hi: int, last_lo: int, have_last: bool,
                  max_jump: int) -> bool:
    """A record could start at ``buf[pos]``: a believable timestamp, then a frame header
    whose frame fits in the buffer."""
    if pos + 8 + 3 > n:
        return False
    if not _near(_u32(buf, pos), _u32(buf, pos + 4), last_hi, last_lo, have_last, max_jump):
        return False
    return frame_len(buf, pos + 8, n) >= 0


def _frame_good(buf, fp: int, mid: int, crc_extra, beyond_extra: int) -> bool:
    """The frame at ``buf[fp]`` is accepted by the ``crc_extra`` rule of its id."""
    extra = int(crc_extra[mid]) if mid < len(crc_extra) else beyond_extra
    if extra == BAD:
        return False
    if extra == NO_CRC:
        return True
    return crc_ok(buf, fp, extra)


def _scan(buf, wanted, crc_extra, beyond_wanted: bool, beyond_extra: int, max_jump: int,
          state, out_pos, out_flen, out_cum) -> int:
    """Find the records to decode from where ``state`` says, until the buffer ends or
    the outputs are full: out_pos[k] the record's offset, out_flen[k] its frame's length,
    out_cum[k] (records, bad frames, resyncs, skipped bytes) counted from the start of
    the buffer up to it. ``wanted[id]``: decode this id; ``crc_extra[id]``: its CRC
    extra, or BAD / NO_CRC. Returns the number of records written; ``state`` then holds
    the counters so far and where to resume (fewer records than room: the buffer is
    done)."""
    n = len(buf)
    cap = len(out_pos)
    pos = int(state[ST_POS])
    last_hi, last_lo = int(state[ST_LAST_HI]), int(state[ST_LAST_LO])
    have_last = state[ST_HAVE_LAST] != 0
    records, bad = int(state[ST_RECORDS]), int(state[ST_BAD])
    resyncs, skipped = int(state[ST_RESYNCS]), int(state[ST_SKIPPED])
    k = 0
    while pos + 8 < n and k < cap:
        hi, lo = _u32(buf, pos), _u32(buf, pos + 4)
        fp = pos + 8
        flen = frame_len(buf, fp, n)
        ok_ts = _near(hi, lo, last_hi, last_lo, have_last, max_jump)
        good = False
        if flen >= 0 and ok_ts:
            mid = msg_id(buf, fp)
            if not (wanted[mid] if mid < len(wanted) else beyond_wanted):
                nxt = fp + flen
                if nxt + 8 >= n or _plausible_at(buf, nxt, n, hi, lo, True, max_jump):
                    records += 1
                    last_hi, last_lo, have_last = hi, lo, True
                    pos = nxt
                    continue
            good = _frame_good(buf, fp, mid, crc_extra, beyond_extra)
        if not good:
            bad += 1
            if flen >= 0 and ok_ts:
                # the next record lines up after this damaged frame: skip just it
                nxt = fp + flen
                if nxt + 8 >= n or _plausible_at(buf, nxt, n, last_hi, last_lo, have_last,
                                                 max_jump):
                    pos = nxt
                    continue
            resyncs += 1
            q = pos + 1
            while q + 8 < n and not _plausible_at(buf, q, n, last_hi, last_lo, have_last,
                                                  max_jump):
                q += 1
            skipped += q - pos
            pos = q
            continue
        records += 1
        last_hi, last_lo, have_last = hi, lo, True
        out_pos[k] = pos
        out_flen[k] = flen
        out_cum[k, 0] = records
        out_cum[k, 1] = bad
        out_cum[k, 2] = resyncs
        out_cum[k, 3] = skipped
        k += 1
        pos = fp + flen
    state[ST_POS] = pos
    state[ST_LAST_HI], state[ST_LAST_LO] = last_hi, last_lo
    state[ST_HAVE_LAST] = 1 if have_last else 0
    state[ST_RECORDS], state[ST_BAD] = records, bad
    state[ST_RESYNCS], state[ST_SKIPPED] = resyncs, skipped
    return k


plain_scan_kernel = _scan
#: :func:`_scan`'s argument types, for the ahead-of-time build (compiled.entry)
SCAN_ARGS = ("Array(uint8, 1, 'C', readonly=True), bool_[::1], int16[::1], boolean, int64, "
             "int64, int64[::1], int64[::1], int64[::1], int64[:, ::1]")

if njit is not None:
    _header_len = compiled_helper(header_len)
    _frame_len = compiled_helper(frame_len)
    _u32_c = compiled_helper(_u32)
    _near_c = compiled_helper(_near)
    _callees = {
        "frame_len": _frame_len,
        "msg_id": compiled_helper(msg_id),
        "_u32": _u32_c,
        "_near": _near_c,
        "_plausible_at": compiled_helper(_plausible_at, _u32=_u32_c, _near=_near_c,
                                         frame_len=_frame_len),
        "_frame_good": compiled_helper(
            _frame_good, crc_ok=compiled_helper(
                crc_ok, header_len=_header_len,
                # a global array is a constant of the compiled code (a tuple, of Python's)
                CRC_TABLE=np.array(CRC_TABLE, dtype=np.int64))),
    }
    scan_kernel = entry(__name__, "scan", njit(cache=True, nogil=True)(types.FunctionType(
        _scan.__code__, {**_scan.__globals__, **_callees}, "scan_kernel")), SCAN_ARGS)
elif HAVE_COMPILED:  # ahead of time
    scan_kernel = entry(__name__, "scan")
else:  # pragma: no cover - depends on the environment
    scan_kernel = plain_scan_kernel


class Scanner:
    """The record loop over one buffer, a batch of records at a time (the offline path
    decodes the first records while the rest is still unscanned). ``compiled``: run
    ``scan_kernel`` (compiled), else ``plain_scan_kernel``."""

    def __init__(self, buf: bytes | bytearray, wanted: np.ndarray, crc_extra: np.ndarray,
                 beyond_wanted: bool, beyond_extra: int, max_jump_us: int,
                 compiled: bool = HAVE_COMPILED):
        if not 0 <= max_jump_us <= MAX_JUMP_LIMIT:
            raise ValueError(f"max_jump_us must be in [0, {MAX_JUMP_LIMIT}]")
        self.arr = np.frombuffer(buf, dtype=np.uint8)
        self.compiled = compiled and HAVE_COMPILED
        # plain Python reads a bytes object's items as ints (a numpy array's as numpy
        # scalars, several times slower)
        self._buf = self.arr if self.compiled else bytes(buf)
        self._kernel = scan_kernel if self.compiled else plain_scan_kernel
        self._args = (wanted, crc_extra, bool(beyond_wanted), int(beyond_extra),
                      int(max_jump_us))
        self.state = np.zeros(N_STATE, dtype=np.int64)
        self.done = len(buf) <= 8

    def next(self, max_records: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                               np.ndarray, np.ndarray]:
        """Up to ``max_records`` more records: (timestamps [us], frame offsets (record
        offset + 8), frame lengths, message ids, cumulative counters per record). Fewer:
        the buffer is done, and :meth:`totals` are final."""
        if self.done:
            e = np.empty(0, dtype=np.int64)
            return np.empty(0, dtype=np.uint64), e, e, e, np.empty((0, 4), dtype=np.int64)
        # a record is at least 16 bytes, which bounds what is left
        cap = min(max_records, (len(self.arr) - int(self.state[ST_POS])) // 16 + 1)
        pos = np.empty(cap, dtype=np.int64)
        flen = np.empty(cap, dtype=np.int64)
        cum = np.empty((cap, 4), dtype=np.int64)
        k = self._kernel(self._buf, *self._args, self.state, pos, flen, cum)
        self.done = k < cap
        arr = self.arr
        pos = pos[:k]
        us = arr[pos[:, None] + np.arange(8)].view(">u8").ravel().astype(np.uint64)
        fp = pos + 8
        v2 = arr[fp] == 0xFD
        ids = np.where(v2, arr[fp + 7].astype(np.int64) | (arr[fp + 8].astype(np.int64) << 8)
                       | (arr[fp + 9].astype(np.int64) << 16), arr[fp + 5].astype(np.int64))
        return us, fp, flen[:k], ids, cum[:k]

    def totals(self) -> np.ndarray:
        """(records, bad frames, resyncs, skipped bytes) so far."""
        st = self.state
        return np.array((st[ST_RECORDS], st[ST_BAD], st[ST_RESYNCS], st[ST_SKIPPED]),
                        dtype=np.int64)
