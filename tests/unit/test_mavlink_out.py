"""Outgoing messages: every frame decodes with pymavlink with the right identity and
fields, STATUSTEXT chunking (exact multiples of 50 included), per-link sequence
numbers, the STATUSTEXT rate limiter and the output-rate scheduler."""

from __future__ import annotations

import math

import pytest

from synthair_companion.mavlink.dialect import mavlink, new_parser
from synthair_companion.mavlink.encode import (
    AIRSPEED_SENSOR_UNHEALTHY,
    AIRSPEED_SENSOR_USING,
    MavlinkPacker,
    OutputEncoder,
    Severity,
)
from synthair_companion.outputs.mavlink_out import RateScheduler, StatusRateLimiter

T0 = 1_531_943_810.0


def decode(frame: bytes):
    msg = new_parser().decode(bytearray(frame))
    assert msg.get_type() != "BAD_DATA"
    return msg


def roundtrip(msgs, sysid: int = 42):
    packer = MavlinkPacker(sysid)
    return [decode(packer.pack(m)) for m in msgs]


def reassemble(msgs) -> str:
    """STATUSTEXT reassembly as MAVSDK's MavlinkStatustextHandler does it."""
    out, acc, last_id = [], b"", 0
    for m in msgs:
        text = bytes(m.text) if isinstance(m.text, bytes | bytearray) else m.text.encode()
        if m.id == 0:
            out.append(text.decode())
            continue
        if m.id != last_id:
            acc, last_id = b"", m.id
        acc += text
        if len(text) < 50:
            out.append(acc.decode())
    return "|".join(out)


def test_heartbeat_identity():
    (m,) = roundtrip([OutputEncoder().heartbeat()])
    assert m.get_type() == "HEARTBEAT"
    assert (m.get_srcSystem(), m.get_srcComponent()) == (42, 191)
    assert (m.type, m.autopilot) == (18, 8)  # ONBOARD_CONTROLLER, INVALID
    assert (m.base_mode, m.custom_mode, m.system_status, m.mavlink_version) == (0, 0, 4, 3)
    assert m.get_header().mlen > 0 and decode(MavlinkPacker(1).pack(OutputEncoder().heartbeat()))


def test_airdata_set_decodes_with_fields_and_units():
    enc = OutputEncoder(boot_time_s=T0)
    msgs = roundtrip(enc.airdata(T0 + 12.345, 21.4, 0.8, True, -0.3, False, temperature_c=18.26))
    assert [m.get_type() for m in msgs] == ["AIRSPEED"] + ["NAMED_VALUE_FLOAT"] * 4
    a = msgs[0]
    assert a.get_msgId() == 295
    assert a.airspeed == pytest.approx(21.4, abs=1e-5)
    assert a.temperature == 1826 and a.flags == 0 and math.isnan(a.raw_press)
    nv = {m.name: m for m in msgs[1:]}
    assert set(nv) == {"SYN_ASPD", "SYN_ASIG", "PITOT_RES", "PITOT_FLT"}
    assert nv["SYN_ASPD"].value == pytest.approx(21.4, abs=1e-5)
    assert nv["SYN_ASIG"].value == pytest.approx(0.8, abs=1e-6)
    assert nv["PITOT_RES"].value == pytest.approx(-0.3, abs=1e-6)
    assert nv["PITOT_FLT"].value == 0.0
    assert all(m.time_boot_ms == 12345 for m in nv.values())


def test_invalid_estimate_is_flagged_unhealthy_and_nan():
    enc = OutputEncoder()
    msgs = roundtrip(enc.airdata(T0, 19.0, 5.0, False, None, True))
    a, nv = msgs[0], {m.name: m for m in msgs[1:]}
    assert a.flags & AIRSPEED_SENSOR_UNHEALTHY
    assert a.temperature == 32767  # unknown
    assert math.isnan(nv["SYN_ASPD"].value) and math.isnan(nv["PITOT_RES"].value)
    assert nv["PITOT_FLT"].value == 1.0
    (u,) = roundtrip([enc.airspeed(20.0, True, using=True)])
    assert u.flags == AIRSPEED_SENSOR_USING
    assert enc.time_boot_ms(T0) == 0  # boot = first time seen


def test_wind_cov_variances_and_accuracies():
    enc = OutputEncoder()
    (w,) = roundtrip([enc.wind_cov(T0 + 0.5, (3.0, -4.0, 0.25), (0.5, 0.7, 0.04), 120.0)])
    assert w.get_msgId() == 231
    assert w.time_usec == int(round((T0 + 0.5) * 1e6))
    assert (w.wind_x, w.wind_y, w.wind_z) == pytest.approx((3.0, -4.0, 0.25))
    assert w.var_horiz == pytest.approx(1.2) and w.var_vert == pytest.approx(0.04)
    assert w.horiz_accuracy == pytest.approx(math.sqrt(1.2), rel=1e-6)
    assert w.vert_accuracy == pytest.approx(0.2, rel=1e-6)
    assert w.wind_alt == pytest.approx(120.0)
    (u,) = roundtrip([enc.wind_cov(T0, (1.0, 2.0, 0.0), None)])
    assert math.isnan(u.var_horiz) and u.horiz_accuracy == 0.0 and math.isnan(u.wind_alt)


def test_stream_request_messages():
    enc = OutputEncoder()
    c, off, r = roundtrip([
        enc.set_message_interval(1, 1, 105, 50.0),
        enc.set_message_interval(1, 1, 105, 0.0),
        enc.request_data_stream(1, 1, 10, 10),
    ])
    assert (c.command, c.param1, c.param2, c.target_system) == (511, 105.0, 20000.0, 1)
    assert off.param2 == -1.0
    assert (r.req_stream_id, r.req_message_rate, r.start_stop) == (10, 10, 1)


def test_named_value_float_name_limits():
    enc = OutputEncoder()
    with pytest.raises(ValueError):
        enc.named_value_float("TOO_LONG_NAME", 1.0, T0)
    with pytest.raises(ValueError):
        enc.named_value_float("", 1.0, T0)


def test_sequence_numbers_advance_per_link():
    enc = OutputEncoder()
    a, b = MavlinkPacker(1), MavlinkPacker(1)
    seq_a = [decode(a.pack(enc.heartbeat())).get_seq() for _ in range(300)]
    seq_b = [decode(b.pack(enc.heartbeat())).get_seq() for _ in range(3)]
    assert seq_a[:3] == [0, 1, 2] and seq_a[255:258] == [255, 0, 1]  # wraps at 256
    assert seq_b == [0, 1, 2]  # independent of the other link
    a.src_system = 7
    assert decode(a.pack(enc.heartbeat())).get_srcSystem() == 7


@pytest.mark.parametrize(
    ("length", "chunks", "last_len"),
    [(1, 1, 1), (49, 1, 49), (50, 1, 50), (51, 2, 1), (99, 2, 49), (100, 3, 0),
     (101, 3, 1), (150, 4, 0)],
)
def test_statustext_chunking(length, chunks, last_len):
    enc = OutputEncoder()
    text = "".join(chr(ord("A") + i % 26) for i in range(length))
    msgs = roundtrip(enc.statustext(Severity.CRITICAL, text))
    assert len(msgs) == chunks
    assert all(m.severity == 2 for m in msgs)
    if chunks == 1:
        assert msgs[0].id == 0 and msgs[0].chunk_seq == 0  # "only chunk, emit now"
    else:
        assert len({m.id for m in msgs}) == 1 and msgs[0].id != 0
        assert [m.chunk_seq for m in msgs] == list(range(chunks))
        assert all(len(m.text) == 50 for m in msgs[:-1])
    assert len(msgs[-1].text) == last_len
    assert reassemble(msgs) == text


def test_statustext_ids_differ_and_text_is_sanitised():
    enc = OutputEncoder()
    long = "PITOT FAIL: residual -9.8 m/s for 0.3 s, using synthetic ASPD 21.4 m/s"
    a, b = enc.statustext(2, long), enc.statustext(5, long)
    assert a[0].id != b[0].id and a[0].id > 0
    msgs = roundtrip(a + b + enc.statustext(4, "wind 5\u00b0\x00ok"))
    assert reassemble(msgs) == f"{long}|{long}|wind 5? ok"
    huge = roundtrip(enc.statustext(6, "x" * 1000))
    assert len(huge) == 4 and reassemble(huge).endswith("...")
    assert len(reassemble(huge)) == 199
    with pytest.raises(ValueError):
        enc.statustext(9, "bad severity")


def test_every_frame_is_mavlink2_and_passes_crc():
    enc = OutputEncoder()
    p = MavlinkPacker(1)
    frames = [p.pack(m) for m in (
        [enc.heartbeat(), enc.wind_cov(T0, (1, 2, 3), (1, 1, 1))]
        + enc.airdata(T0, 20.0, 1.0, True, 0.1, False)
        + enc.statustext(2, "y" * 120)
    )]
    parser = new_parser()
    msgs = parser.parse_buffer(b"".join(frames))
    assert len(msgs) == len(frames)
    assert all(f[0] == 0xFD for f in frames)
    assert not any(m.get_type() == "BAD_DATA" for m in msgs)
    assert isinstance(msgs[0], mavlink.MAVLink_heartbeat_message)


# --- rate limiter -------------------------------------------------------------------


def test_rate_limiter_passes_first_and_bounds_a_flapping_sensor():
    rl = StatusRateLimiter()
    sent = []
    immediate = 0
    t = T0
    # a sensor flapping at 10 Hz for 60 s: 600 transitions
    for i in range(600):
        text = "PITOT FAIL" if i % 2 == 0 else "PITOT OK again"
        passed = rl.offer("pitot", t, 2 if i % 2 == 0 else 5, text)
        immediate += len(passed)
        sent += [(t, s) for s in passed + rl.poll(t)]
        t += 0.1
    assert sent[0][1].text == "PITOT FAIL" and sent[0][0] == T0  # no delay for the first
    # 3 burst tokens + one per 10 s over 60 s -> at most 9 messages, >= 1 s apart
    assert 7 <= len(sent) <= 9
    gaps = [b[0] - a[0] for a, b in zip(sent, sent[1:], strict=False)]
    assert min(gaps) >= 1.0 - 1e-9
    assert rl.sent == len(sent) and rl.suppressed == 600 - immediate
    assert any("suppressed" in s.text for _, s in sent[1:])
    # when the flapping stops, the latest state is delivered with the summary
    last_text = "PITOT OK again"
    out = []
    while not out:
        out = rl.poll(t)
        t += 0.1
        assert t < T0 + 100
    assert out[0].text.startswith(last_text) and "(suppressed" in out[0].text
    assert rl.poll(t + 100) == []  # nothing pending any more


def test_rate_limiter_summary_counts_and_keys_are_independent():
    rl = StatusRateLimiter(min_interval_s=1.0, burst=1, refill_interval_s=5.0)
    assert [s.text for s in rl.offer("pitot", 0.0, 2, "FAIL 1")] == ["FAIL 1"]
    assert rl.offer("pitot", 0.2, 5, "OK 1") == []
    assert rl.offer("pitot", 0.4, 2, "FAIL 2") == []
    assert rl.offer("gnss", 0.5, 4, "GNSS degraded") != []  # another key is not held up
    assert rl.poll(4.9) == []  # the pitot token comes back at 5 s
    (s,) = rl.poll(5.0)
    assert s.text == "FAIL 2 (suppressed 1 message)" and s.severity == 2 and s.key == "pitot"
    assert rl.suppressed_for("pitot") == 2
    (s,) = rl.offer("pitot", 10.0, 5, "OK 2")
    assert s.text == "OK 2"


def test_rate_limiter_global_bucket_caps_many_keys():
    rl = StatusRateLimiter(global_burst=5, global_refill_interval_s=1.0)
    sent = sum(len(rl.offer(f"k{i}", 0.0, 4, "x")) for i in range(20))
    assert sent == 5
    assert len(rl.poll(0.5)) == 0
    assert len(rl.poll(2.0)) == 2  # two global tokens back after 2 s


def test_rate_limiter_restarts_when_time_goes_back():
    rl = StatusRateLimiter(burst=1)
    assert rl.offer("pitot", 100.0, 2, "a")
    assert not rl.offer("pitot", 100.5, 2, "b")
    assert rl.offer("pitot", 10.0, 2, "c")  # a looped log: time restarted


# --- scheduler ----------------------------------------------------------------------


def count(sched: RateScheduler, times) -> dict[str, int]:
    c: dict[str, int] = {}
    for t in times:
        for name in sched.due(t):
            c[name] = c.get(name, 0) + 1
    return c


def test_scheduler_default_rates_from_25hz_steps():
    s = RateScheduler()
    c = count(s, [T0 + i * 0.04 for i in range(25 * 60)])  # 60 s of 25 Hz steps
    assert abs(c["airspeed"] - 600) <= 1
    assert abs(c["wind"] - 120) <= 1
    assert abs(c["heartbeat"] - 60) <= 1


def test_scheduler_steps_at_the_output_rate_with_jitter_lose_nothing():
    import random

    rng = random.Random(5)
    # 10 Hz samples stamped on arrival: +-20 ms of jitter around the sender's grid
    times = [T0 + 0.1 * i + rng.uniform(-0.02, 0.02) for i in range(1000)]
    c = count(RateScheduler({"airspeed": 10.0}), times)
    assert c["airspeed"] == 1000  # each step is the nearest to one due time
    # a sender 0.5 % slow: every step is still sent (we cannot send more than we have)
    slow = [T0 + 0.1005 * i + rng.uniform(-0.02, 0.02) for i in range(1000)]
    assert count(RateScheduler({"airspeed": 10.0}), slow)["airspeed"] == 1000
    # 0.5 % fast: the output stays at 10 Hz (5 of 1000 steps skipped over 100 s)
    fast = [T0 + 0.0995 * i + rng.uniform(-0.02, 0.02) for i in range(1000)]
    n = count(RateScheduler({"airspeed": 10.0}), fast)["airspeed"]
    assert abs(n - 0.0995 * 999 * 10) <= 2


def test_scheduler_gap_and_time_going_back():
    s = RateScheduler({"airspeed": 10.0, "off": 0.0})
    assert s.due(T0) == ["airspeed"]
    assert s.due(T0 + 0.05) == []
    assert s.due(T0 + 0.1) == ["airspeed"]
    assert s.due(T0 + 5.0) == ["airspeed"]  # after a gap: once, no catch-up burst
    assert s.due(T0 + 5.02) == []
    assert s.due(T0 + 1.0) == ["airspeed"]  # time went back: restart
    assert s.count["off"] == 0
    with pytest.raises(ValueError):
        RateScheduler({"airspeed": -1.0})
