"""The tlog record loop of ``tlog._scan`` compiled (numba), for the fast offline path.

One pass over the buffer finds every record that ``_scan(..., fast=True)`` would
yield: the same framing (MAVLink v1/v2, signed v2), the same skip of unwanted ids
by length, the same CRC-16/MCRF4XX check with the message's CRC extra as
``fastdecode`` does, and the same recovery from damaged frames and resynchronisation
on garbage (``_plausible``). Python then only unpacks the payloads of the records
found. The counters (records, bad frames, resyncs, skipped bytes) are kept per
yielded record so a consumer that stops early sees the statistics it would have seen.
"""

from __future__ import annotations

import numpy as np

from synthair_companion.compiled import HAVE_NUMBA, njit

#: message ids below this are looked up in tables; a larger wanted id -> Python loop
ID_TABLE = 65536


def _ts(buf, pos):  # pragma: no cover - compiled
    us = np.uint64(0)
    for i in range(8):
        us = (us << np.uint64(8)) | np.uint64(buf[pos + i])
    return us


def _frame_len(buf, fp, n):  # pragma: no cover - compiled
    """dialect.frame_length: total frame length at fp, or -1."""
    if fp + 3 > n:
        return -1
    magic = buf[fp]
    if magic == 0xFD:
        total = int(buf[fp + 1]) + (25 if buf[fp + 2] & 0x01 else 12)
    elif magic == 0xFE:
        total = int(buf[fp + 1]) + 8
    else:
        return -1
    return total if fp + total <= n else -1


def _near(us, last_us, have_last, max_jump):  # pragma: no cover - compiled
    if not have_last:
        return True
    d = us - last_us if us >= last_us else last_us - us
    return d <= max_jump


def _plausible_at(buf, pos, n, last_us, have_last, max_jump):  # pragma: no cover
    """tlog._plausible."""
    if pos + 8 + 3 > n:
        return False
    if not _near(_ts(buf, pos), last_us, have_last, max_jump):
        return False
    return _frame_len(buf, pos + 8, n) >= 0


def _frame_ok(buf, fp, flen, crc_extra):  # pragma: no cover - compiled
    """FastDecoder.decode would return a message (known id, length, CRC)."""
    if buf[fp] == 0xFE:
        hlen = 6
        mid = int(buf[fp + 5])
    else:
        hlen = 10
        mid = int(buf[fp + 7]) | (int(buf[fp + 8]) << 8) | (int(buf[fp + 9]) << 16)
    if mid >= crc_extra.shape[0] or crc_extra[mid] < 0:
        return False
    end = hlen + int(buf[fp + 1])
    if flen < end + 2:
        return False
    crc = 0xFFFF
    for i in range(fp + 1, fp + end + 1):
        b = int(buf[i]) if i < fp + end else int(crc_extra[mid])
        tmp = (b ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc == (int(buf[fp + end]) | (int(buf[fp + end + 1]) << 8))


#: Resumable scan state (``scan_kernel``'s ``state``, uint64): where the next record
#: starts, the last good timestamp and whether there is one, the counters.
ST_POS, ST_LAST_US, ST_HAVE_LAST, ST_RECORDS, ST_BAD, ST_RESYNCS, ST_SKIPPED = range(7)
N_STATE = 7


def _scan_nb(buf, wanted, crc_extra, max_jump, state, out_us, out_pos, out_flen,
             out_cum):  # pragma: no cover - compiled
    """Fill out_* for each record to yield, from where ``state`` says and until the
    buffer ends or the outputs are full; out_cum[k] = (records, bad frames, resyncs,
    skipped bytes) after record k, counted from the start of the buffer. Returns the
    number of records written; ``state`` then holds the totals so far (and where to
    resume: fewer records than room means the buffer is done)."""
    n = buf.shape[0]
    cap = out_us.shape[0]
    # int64 locals (uint64 with int64 arithmetic would be float64 in numba)
    pos = np.int64(state[ST_POS])
    last_us = state[ST_LAST_US]
    have_last = state[ST_HAVE_LAST] != 0
    records, bad = np.int64(state[ST_RECORDS]), np.int64(state[ST_BAD])
    resyncs, skipped = np.int64(state[ST_RESYNCS]), np.int64(state[ST_SKIPPED])
    k = 0
    while pos + 8 < n and k < cap:
        us = _ts(buf, pos)
        fp = pos + 8
        flen = _frame_len(buf, fp, n)
        ok_ts = _near(us, last_us, have_last, max_jump)
        good = False
        if flen >= 0 and ok_ts:
            if flen >= 8:
                if buf[fp] == 0xFD:
                    mid = int(buf[fp + 7]) | (int(buf[fp + 8]) << 8) | (int(buf[fp + 9]) << 16)
                else:
                    mid = int(buf[fp + 5])
                if not (mid < wanted.shape[0] and wanted[mid]):
                    nxt = fp + flen
                    if nxt + 8 >= n or _plausible_at(buf, nxt, n, us, True, max_jump):
                        records += 1
                        last_us = us
                        have_last = True
                        pos = nxt
                        continue
            good = _frame_ok(buf, fp, flen, crc_extra)
        if not good:
            bad += 1
            if flen >= 0 and ok_ts:
                nxt = fp + flen
                if nxt + 8 >= n or _plausible_at(buf, nxt, n, last_us, have_last, max_jump):
                    pos = nxt
                    continue
            resyncs += 1
            q = pos + 1
            while q + 8 < n and not _plausible_at(buf, q, n, last_us, have_last, max_jump):
                q += 1
            skipped += q - pos
            pos = q
            continue
        records += 1
        last_us = us
        have_last = True
        out_us[k] = us
        out_pos[k] = pos
        out_flen[k] = flen
        out_cum[k, 0] = records
        out_cum[k, 1] = bad
        out_cum[k, 2] = resyncs
        out_cum[k, 3] = skipped
        k += 1
        pos = fp + flen
    state[ST_POS] = np.uint64(pos)
    state[ST_LAST_US] = last_us
    state[ST_HAVE_LAST] = np.uint64(1 if have_last else 0)
    state[ST_RECORDS], state[ST_BAD] = np.uint64(records), np.uint64(bad)
    state[ST_RESYNCS], state[ST_SKIPPED] = np.uint64(resyncs), np.uint64(skipped)
    return k


if HAVE_NUMBA:
    _ts = njit(cache=True, nogil=True)(_ts)
    _frame_len = njit(cache=True, nogil=True)(_frame_len)
    _near = njit(cache=True, nogil=True)(_near)
    _plausible_at = njit(cache=True, nogil=True)(_plausible_at)
    _frame_ok = njit(cache=True, nogil=True)(_frame_ok)
    scan_kernel = njit(cache=True, nogil=True)(_scan_nb)
else:  # pragma: no cover - depends on the environment
    scan_kernel = None


class Scanner:
    """The compiled record loop over one buffer, a batch of records at a time (the
    offline path decodes the first records while the rest is still unscanned)."""

    def __init__(self, buf: bytes | bytearray, wanted: np.ndarray, crc_extra: np.ndarray,
                 max_jump_us: int):
        self.arr = np.frombuffer(buf, dtype=np.uint8)
        self.wanted, self.crc_extra = wanted, crc_extra
        self.max_jump = np.uint64(max_jump_us)
        self.state = np.zeros(N_STATE, dtype=np.uint64)
        self.done = len(buf) <= 8

    def next(self, max_records: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                               np.ndarray]:
        """Up to ``max_records`` more records: (timestamps [us], frame offsets (record
        offset + 8), message ids, cumulative counters per record). Fewer: the buffer
        is done, and :meth:`totals` are final."""
        if self.done:
            e = np.empty(0, dtype=np.int64)
            return np.empty(0, dtype=np.uint64), e, e, np.empty((0, 4), dtype=np.int64)
        # a record is at least 16 bytes, which bounds what is left
        cap = min(max_records, (len(self.arr) - int(self.state[ST_POS])) // 16 + 1)
        us = np.empty(cap, dtype=np.uint64)
        pos = np.empty(cap, dtype=np.int64)
        flen = np.empty(cap, dtype=np.int64)
        cum = np.empty((cap, 4), dtype=np.int64)
        k = scan_kernel(self.arr, self.wanted, self.crc_extra, self.max_jump, self.state,
                        us, pos, flen, cum)
        self.done = k < cap
        arr = self.arr
        fp = pos[:k] + 8
        v2 = arr[fp] == 0xFD
        ids = np.where(v2, arr[fp + 7].astype(np.int64) | (arr[fp + 8].astype(np.int64) << 8)
                       | (arr[fp + 9].astype(np.int64) << 16), arr[fp + 5].astype(np.int64))
        return us[:k], fp, ids, cum[:k]

    def totals(self) -> np.ndarray:
        """(records, bad frames, resyncs, skipped bytes) so far."""
        st = self.state
        return np.array((st[ST_RECORDS], st[ST_BAD], st[ST_RESYNCS], st[ST_SKIPPED]),
                        dtype=np.int64)
