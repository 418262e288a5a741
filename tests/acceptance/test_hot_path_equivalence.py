"""The offline tlog path: the message iterator yields what the record iterator does.

(The EKF's own numerics are checked against plain numpy references in
tests/unit/test_ekf_reference.py; compiled against uncompiled in
tests/acceptance/test_compiled_paths.py.)
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ALFA
from conftest import SITL_PLANE as PLANE

from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.mavlink.tlog import TlogStats, iter_tlog, iter_tlog_messages


def test_message_iterator_matches_record_iterator():
    """iter_tlog_messages (offline hot path) yields iter_tlog's messages and stats, on
    a real log with damaged frames and garbage bytes put in (CRC failures, resyncs)."""
    if not ALFA.exists():
        pytest.fail("shared log not available (tests/data/README.md)")
    buf = bytearray(ALFA.read_bytes())
    recs = list(iter_tlog(bytes(buf), wanted_ids=Decoder.WANTED, fast=True))
    for r in recs[100:5000:97]:
        buf[r.offset + 8 + 7] ^= 0xFF  # a payload byte: CRC failure
    cut = recs[6000].offset
    buf[cut:cut] = b"\x00\xfe\x13garbage" * 3  # a resync
    s1, s2 = TlogStats(), TlogStats()
    recs = list(iter_tlog(bytes(buf), s1, wanted_ids=Decoder.WANTED, fast=True))
    msgs = list(iter_tlog_messages(bytes(buf), s2, wanted_ids=Decoder.WANTED, fast=True))
    assert s1 == s2 and s1.bad_frames > 10 and s1.resyncs > 0
    assert len(recs) == len(msgs)
    for r, (rx, m) in zip(recs, msgs, strict=True):
        assert r.rx_s == rx and r.msg.get_type() == m.get_type()
        h1, h2 = r.msg.get_header(), m.get_header()
        assert h1 == h2
        fields = mavlink.mavlink_map[h1.msgId].fieldnames
        assert [getattr(r.msg, f) for f in fields] == [getattr(m, f) for f in fields]
    # a consumer that stops early sees the statistics up to its last record
    s1, s2 = TlogStats(), TlogStats()
    it1 = iter_tlog(bytes(buf), s1, wanted_ids=Decoder.WANTED, fast=True)
    it2 = iter_tlog_messages(bytes(buf), s2, wanted_ids=Decoder.WANTED, fast=True)
    for _ in range(3000):
        next(it1)
        next(it2)
    assert s1 == s2 and s1.messages == 3000 < len(recs)


def test_message_iterator_on_randomly_damaged_logs():
    """Random byte damage, cuts and truncation: both record loops agree exactly."""
    if not PLANE.exists():
        pytest.fail("shared log not available (tests/data/README.md)")
    buf = PLANE.read_bytes()[:400_000]
    rng = np.random.default_rng(21)
    for case in range(25):
        b = bytearray(buf[: int(rng.integers(0, len(buf)))])
        for _ in range(int(rng.integers(0, 60))):
            if b:
                b[int(rng.integers(len(b)))] = int(rng.integers(256))
        if case % 3 == 0 and len(b) > 20:
            i = int(rng.integers(len(b) - 20))
            del b[i : i + int(rng.integers(1, 20))]
        src = bytes(b) if case % 2 else b
        s1, s2 = TlogStats(), TlogStats()
        a = [(r.rx_s, r.msg.get_header()) for r in
             iter_tlog(src, s1, wanted_ids=Decoder.WANTED, fast=True)]
        c = [(rx, m.get_header()) for rx, m in
             iter_tlog_messages(src, s2, wanted_ids=Decoder.WANTED, fast=True)]
        assert a == c and s1 == s2
