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

from synthair_companion.core.ekf_kernels import HAVE_NUMBA, _njit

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


def _scan_nb(buf, wanted, crc_extra, max_jump, out_us, out_pos, out_flen,
             out_cum):  # pragma: no cover - compiled
    """Fill out_* for each record to yield; out_cum[k] = (records, bad frames,
    resyncs, skipped bytes) after record k; out_cum[-1] (row ``len(out_us)``) the
    totals. Returns the number of records to yield."""
    n = buf.shape[0]
    pos = 0
    last_us = np.uint64(0)
    have_last = False
    k = 0
    records = bad = resyncs = skipped = 0
    while pos + 8 < n:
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
    m = out_us.shape[0]
    out_cum[m, 0] = records
    out_cum[m, 1] = bad
    out_cum[m, 2] = resyncs
    out_cum[m, 3] = skipped
    return k


if HAVE_NUMBA:
    _ts = _njit(cache=True, nogil=True)(_ts)
    _frame_len = _njit(cache=True, nogil=True)(_frame_len)
    _near = _njit(cache=True, nogil=True)(_near)
    _plausible_at = _njit(cache=True, nogil=True)(_plausible_at)
    _frame_ok = _njit(cache=True, nogil=True)(_frame_ok)
    scan_kernel = _njit(cache=True, nogil=True)(_scan_nb)
else:  # pragma: no cover - depends on the environment
    scan_kernel = None


def scan(buf: bytes | bytearray, wanted: np.ndarray, crc_extra: np.ndarray,
         max_jump_us: int) -> tuple[list[int], list[int], list[int], np.ndarray]:
    """(timestamps [us], record offsets, frame lengths, cumulative counters): see
    :func:`_scan_nb`. A record is at least 16 bytes, which bounds the output size."""
    arr = np.frombuffer(buf, dtype=np.uint8)
    cap = len(buf) // 16 + 1
    us = np.empty(cap, dtype=np.uint64)
    pos = np.empty(cap, dtype=np.int64)
    flen = np.empty(cap, dtype=np.int64)
    cum = np.zeros((cap + 1, 4), dtype=np.int64)
    k = scan_kernel(arr, wanted, crc_extra, np.uint64(max_jump_us), us, pos, flen, cum)
    cum = np.concatenate((cum[:k], cum[cap:]))
    return us[:k].tolist(), pos[:k].tolist(), flen[:k].tolist(), cum
