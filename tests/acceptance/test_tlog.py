"""Robust tlog reading and the fast decoder."""

from __future__ import annotations

import struct

from conftest import ALFA, SITL_PLANE

from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.mavlink.tlog import TlogStats, iter_tlog


def test_every_frame_of_the_real_flight_is_read():
    st = TlogStats()
    n = sum(1 for _ in iter_tlog(ALFA, st))
    # data README: 26,170 frames with valid CRC plus 13 that pymavlink's stream parser
    # loses; all of them carry valid CRCs when read record by record
    assert n >= 26_170 and st.bad_frames == 0


def test_corruption_is_skipped_counted_and_survived():
    buf = bytearray(ALFA.read_bytes())
    good = sum(1 for _ in iter_tlog(bytes(buf)))
    # flip payload bytes in 20 records and smash a header in the middle
    recs = list(iter_tlog(bytes(buf)))
    for r in recs[1000:21000:1000]:
        buf[r.offset + 8 + 12] ^= 0xFF
    mid = recs[13000].offset
    buf[mid + 8: mid + 8 + 4] = b"\x00\x00\x00\x00"
    buf[recs[15000].offset: recs[15000].offset] = b"garbage!" * 3  # inserted junk
    st = TlogStats()
    n = sum(1 for _ in iter_tlog(bytes(buf), st))
    assert st.bad_frames >= 20 and st.resyncs >= 1
    assert good - 30 <= n <= good - 20


def test_v1_and_signed_v2_frames_are_read(tmp_path):
    mav1 = mavlink.MAVLink(None, 1, 1)
    mav1.WIRE_PROTOCOL_VERSION = "1.0"
    mav2 = mavlink.MAVLink(None, 1, 1)
    mav2.signing.secret_key = bytes(range(32))
    mav2.signing.sign_outgoing = True
    mav2.signing.link_id = 0
    mav2.signing.timestamp = 1
    out = bytearray()
    for i in range(10):
        m = mavlink.MAVLink_attitude_message(i * 100, 0.1, 0.2, 0.3, 0, 0, 0)
        f = m.pack(mav2 if i % 2 else mav1, force_mavlink1=not i % 2)
        out += struct.pack(">Q", 1_700_000_000_000_000 + i * 100_000) + f
    recs = list(iter_tlog(bytes(out)))
    assert len(recs) == 10
    assert all(abs(r.msg.roll - 0.1) < 1e-6 for r in recs)


def test_fast_decoder_equals_pymavlink_on_the_shared_logs():
    for log in (ALFA, SITL_PLANE):
        slow = list(iter_tlog(log, wanted_ids=Decoder.WANTED))[:20000]
        fast = list(iter_tlog(log, wanted_ids=Decoder.WANTED, fast=True))[:20000]
        assert len(slow) == len(fast)
        for a, b in zip(slow, fast, strict=True):
            assert a.msg.get_type() == b.msg.get_type()
            for f in a.msg.get_fieldnames():
                va, vb = getattr(a.msg, f), getattr(b.msg, f)
                assert va == vb or (va != va and vb != vb), (a.msg.get_type(), f)
