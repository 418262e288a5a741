"""Links on real loopback sockets, a TCP server restart, a pty as serial port, and
MAVLink2 signing. Every wait is bounded (the whole file runs in a few seconds)."""

from __future__ import annotations

import asyncio
import base64
import os
import socket
import time

import pytest

from synthair_companion.links import (
    Backoff,
    LinkState,
    LinkUrlError,
    Router,
    open_link,
    parse_link_url,
)
from synthair_companion.mavlink.dialect import mavlink, new_parser
from synthair_companion.mavlink.encode import MavlinkPacker
from synthair_companion.mavlink.framing import FrameParser, LinkStats
from synthair_companion.mavlink.signing import (
    SigningConfig,
    SigningKeyError,
    load_signing_key,
    parse_signing_key,
)

KEY = bytes(range(32))
WRONG_KEY = bytes(range(1, 33))


def run(coro, timeout: float = 10.0):
    return asyncio.run(asyncio.wait_for(coro, timeout))


async def until(pred, timeout: float = 2.0, step: float = 0.005) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        await asyncio.sleep(step)
    return pred()


def hb(seq_packer: MavlinkPacker, n: int = 1) -> list[bytes]:
    m = mavlink.MAVLink(None)
    return [seq_packer.pack(m.heartbeat_encode(1, 3, 0, 0, 4, 3)) for _ in range(n)]


class FakeClock:
    def __init__(self, t0: float = 1000.0) -> None:
        self.t = t0

    def __call__(self) -> float:
        self.t += 0.001
        return self.t


# --- URLs ---------------------------------------------------------------------------


def test_parse_link_urls():
    u = parse_link_url("udpin:127.0.0.1:14550")
    assert (u.kind, u.host, u.port) == ("udpin", "127.0.0.1", 14550)
    assert parse_link_url("udpin://0.0.0.0:14550").host == "0.0.0.0"
    assert parse_link_url("udp::14550").kind == "udpin"
    assert parse_link_url("udpin::14550").host == "127.0.0.1"  # loopback unless said
    assert parse_link_url("udpout:10.0.0.2:14550").kind == "udpout"
    assert parse_link_url("tcp:localhost:5760").address == ("localhost", 5760)
    assert parse_link_url("tcpin:[::1]:5760").host == "::1"
    s = parse_link_url("/dev/ttyACM0:921600")
    assert (s.kind, s.device, s.baud) == ("serial", "/dev/ttyACM0", 921600)
    assert parse_link_url("serial:/dev/ttyS1").baud == 115200
    assert parse_link_url("/dev/ttyUSB0,57600").baud == 57600
    assert str(parse_link_url("serial:/dev/serial/by-id/usb-Hex_ProfiCNC:57600")) == (
        "serial:/dev/serial/by-id/usb-Hex_ProfiCNC:57600"
    )
    for bad in ("", "udpin:127.0.0.1", "udpin:host:notaport", "tcp:h:70000", "foo:1:2",
                "udpin:::1:14550"):
        with pytest.raises(LinkUrlError):
            parse_link_url(bad)


# --- UDP ----------------------------------------------------------------------------


def test_udp_in_out_roundtrip_and_replies():
    async def main():
        clock = FakeClock()
        got = []
        server = open_link("udpin:127.0.0.1:0", clock=clock, on_message=got.append)
        await server.start()
        assert server.state == LinkState.LISTENING
        port = server.local_address[1]
        client = open_link(f"udpout:127.0.0.1:{port}")
        replies = []
        client.add_listener(replies.append)
        await client.start()
        assert client.state == LinkState.UP

        frames = hb(MavlinkPacker(1, 1), 50)
        for f in frames:
            assert client.send(f)
        assert await until(lambda: len(got) == 50)
        assert [rx.raw for rx in got] == frames  # byte for byte, in order
        assert [rx.msg.get_seq() for rx in got] == list(range(50))
        assert all(rx.msg.get_type() == "HEARTBEAT" for rx in got)
        assert all(rx.rx_time_s > 1000.0 for rx in got)  # from the injected clock
        assert server.stats.rx_frames == 50 and server.stats.bad_frames == 0
        assert server.stats.last_rx_time == got[-1].rx_time_s
        assert server.state == LinkState.UP

        # udpin answers the peer it heard from, with its own seq per message
        server.set_source(7)
        m = mavlink.MAVLink(None)
        for _ in range(3):
            assert server.send_message(m.heartbeat_encode(18, 8, 0, 0, 4, 3))
        assert await until(lambda: len(replies) == 3)
        assert [r.msg.get_seq() for r in replies] == [0, 1, 2]
        assert {(r.msg.get_srcSystem(), r.msg.get_srcComponent()) for r in replies} == {(7, 191)}
        await client.close()
        await server.close()
        assert server.state == LinkState.CLOSED

    run(main())


def test_udpin_replies_to_every_live_peer_and_forgets_silent_ones():
    async def main():
        clock = FakeClock()
        server = open_link("udpin:127.0.0.1:0", clock=clock, peer_timeout_s=5.0)
        await server.start()
        port = server.local_address[1]
        a, b = open_link(f"udpout:127.0.0.1:{port}"), open_link(f"udpout:127.0.0.1:{port}")
        ga, gb = [], []
        a.add_listener(ga.append)
        b.add_listener(gb.append)
        await a.start()
        await b.start()
        assert not server.send(hb(MavlinkPacker(1, 191))[0])  # no peer yet: dropped
        assert server.stats.tx_dropped == 1
        a.send(hb(MavlinkPacker(1, 1))[0])
        b.send(hb(MavlinkPacker(2, 1))[0])
        assert await until(lambda: len(server.peers()) == 2)
        assert server.send(hb(MavlinkPacker(1, 191))[0])
        assert await until(lambda: len(ga) == 1 and len(gb) == 1)
        clock.t += 6.0  # both silent for longer than peer_timeout_s
        assert server.peers() == []
        assert server.state == LinkState.LISTENING
        for link in (a, b, server):
            await link.close()

    run(main())


def test_udp_one_parser_per_peer_frames_split_across_datagrams():
    async def main():
        got = []
        server = open_link("udpin:127.0.0.1:0", on_message=got.append)
        await server.start()
        addr = server.local_address
        fa, fb = hb(MavlinkPacker(1, 1))[0], hb(MavlinkPacker(2, 1))[0]
        sa = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sb = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sa.sendto(fa[:7], addr)  # half a frame from peer A
            await asyncio.sleep(0.02)
            sb.sendto(fb, addr)  # a whole frame from peer B in between
            await asyncio.sleep(0.02)
            sa.sendto(fa[7:], addr)  # the rest from A
            assert await until(lambda: len(got) == 2)
        finally:
            sa.close()
            sb.close()
        assert {rx.msg.get_srcSystem() for rx in got} == {1, 2}
        assert {rx.raw for rx in got} == {fa, fb}
        assert server.stats.bad_frames == 0
        await server.close()

    run(main())


def test_udp_garbage_and_damaged_frames_are_counted_and_skipped():
    async def main():
        got = []
        server = open_link("udpin:127.0.0.1:0", on_message=got.append)
        await server.start()
        f1, f2, f3 = hb(MavlinkPacker(1, 1), 3)
        bad = bytearray(f2)
        bad[-3] ^= 0xFF  # payload byte: CRC mismatch
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.sendto(b"\x00garbage\x55" + f1 + bytes(bad) + f3, server.local_address)
            assert await until(lambda: len(got) == 2)
        finally:
            s.close()
        assert [rx.raw for rx in got] == [f1, f3]
        assert server.stats.bad_frames == 2  # the garbage run and the damaged frame
        await server.close()

    run(main())


def test_frame_parser_resync_never_swallows_the_next_frame():
    stats = LinkStats()
    p = FrameParser(stats)
    frames = hb(MavlinkPacker(1, 1), 5)
    corrupt = bytearray(frames[0])
    corrupt[1] = 250  # length byte: the header now claims a 262-byte frame
    stream = bytes(corrupt) + b"".join(frames[1:]) + b"\x00" * 300
    out = []
    for i in range(0, len(stream), 7):  # dribbled in as a serial port would
        out += p.feed(stream[i : i + 7])
    assert [raw for _, raw in out] == frames[1:]
    assert stats.bad_frames == 2  # the corrupt frame and the trailing zeros


def test_frame_parser_unknown_id_needs_a_following_frame():
    stats = LinkStats()
    p = FrameParser(stats)
    good = hb(MavlinkPacker(1, 1), 2)
    # a v1 "frame" with an id pymavlink does not know (no CRC check for those) that
    # is really noise followed by non-frame bytes
    fake = bytes([0xFE, 2, 0, 1, 1, 222, 0, 0, 0, 0]) + b"\x11\x22"
    out = p.feed(fake + good[0] + good[1])
    assert [raw for _, raw in out] == good


def test_udpout_to_nobody_counts_errors_and_does_not_raise():
    async def main():
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        s.close()  # nothing listens there now
        link = open_link(f"udpout:127.0.0.1:{port}")
        await link.start()
        for f in hb(MavlinkPacker(1, 191), 5):
            link.send(f)
            await asyncio.sleep(0.01)
        assert await until(lambda: link.stats.tx_errors >= 1)
        assert link.state == LinkState.UP
        await link.close()

    run(main())


# --- TCP ----------------------------------------------------------------------------


def test_tcp_client_reconnects_after_the_server_restarts():
    async def main():
        received_by_server: list[bytes] = []
        writers: list[asyncio.StreamWriter] = []
        frames = hb(MavlinkPacker(1, 1), 4)

        async def handle(reader, writer):
            writers.append(writer)
            writer.write(frames[len(writers) - 1])  # one frame per connection
            await writer.drain()
            try:
                while data := await reader.read(4096):
                    received_by_server.append(data)
            except ConnectionError:
                pass

        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        got = []
        states = []
        link = open_link(
            f"tcp:127.0.0.1:{port}",
            on_message=got.append,
            on_state=lambda _l, old, new: states.append(str(new)),
            backoff=Backoff(0.05, 2.0, 0.2),
        )
        await link.start()
        assert await link.wait_up(2.0)
        assert await until(lambda: len(got) == 1)
        assert link.send(frames[3])
        assert await until(lambda: b"".join(received_by_server) == frames[3])

        # the server goes away: the link notices and keeps retrying
        server.close()
        for w in writers:
            w.close()
        await server.wait_closed()
        assert await until(lambda: link.state == LinkState.DOWN)
        assert not link.send(frames[3])  # down: dropped at once, never blocks
        assert link.stats.tx_dropped == 1
        await asyncio.sleep(0.3)  # a few failed attempts with backoff

        # the server comes back on the same port: the link reconnects by itself
        server = await asyncio.start_server(handle, "127.0.0.1", port, reuse_address=True)
        assert await link.wait_up(2.0)
        assert await until(lambda: len(got) == 2)
        assert got[1].raw == frames[1]
        assert link.stats.connects == 2 and link.stats.reconnects == 1
        assert link.stats.disconnects == 1
        assert states[:3] == ["connecting", "up", "down"] and states[-1] == "up"
        await link.close()
        server.close()
        for w in writers:
            w.close()
        await server.wait_closed()

    run(main())


def test_tcpin_serves_several_clients():
    async def main():
        got = []
        link = open_link("tcpin:127.0.0.1:0", on_message=got.append)
        await link.start()
        assert link.state == LinkState.LISTENING
        host, port = link.local_address
        r1, w1 = await asyncio.open_connection(host, port)
        r2, w2 = await asyncio.open_connection(host, port)
        f1, f2 = hb(MavlinkPacker(1, 1))[0], hb(MavlinkPacker(2, 1))[0]
        w1.write(f1[:5])
        w2.write(f2)
        await w1.drain()
        await asyncio.sleep(0.02)
        w1.write(f1[5:])
        assert await until(lambda: len(got) == 2)
        assert {rx.raw for rx in got} == {f1, f2}
        assert link.state == LinkState.UP and len(link.peers()) == 2
        out = hb(MavlinkPacker(1, 191))[0]
        assert link.send(out)
        assert await asyncio.wait_for(r1.readexactly(len(out)), 2) == out
        assert await asyncio.wait_for(r2.readexactly(len(out)), 2) == out
        w1.close()
        w2.close()
        assert await until(lambda: link.state == LinkState.LISTENING)
        await link.close()

    run(main())


def test_event_loop_stays_responsive_while_a_link_cannot_connect():
    async def main():
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        s.close()
        link = open_link(f"tcp:127.0.0.1:{port}", backoff=Backoff(0.02, 2.0, 0.1))
        await link.start()
        worst = 0.0
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            t0 = time.monotonic()
            await asyncio.sleep(0.005)
            worst = max(worst, time.monotonic() - t0 - 0.005)
            link.send(b"\xfd\x00")  # sends while down return at once
        assert link.state == LinkState.DOWN
        assert link.stats.connects == 0 and link.stats.tx_dropped > 10
        assert worst < 0.05
        await link.close()

    run(main())


# --- serial (a pty stands in for the device) -----------------------------------------


def test_serial_link_over_a_pty():
    async def main():
        master, slave = os.openpty()
        path = os.ttyname(slave)
        got = []
        link = open_link(
            f"serial:{path}:57600", on_message=got.append, backoff=Backoff(0.05, 2.0, 0.2)
        )
        await link.start()
        try:
            assert await link.wait_up(2.0)
            frames = hb(MavlinkPacker(1, 1), 10)
            data = b"".join(frames)
            os.write(master, data[:33])
            await asyncio.sleep(0.02)
            os.write(master, data[33:])
            assert await until(lambda: len(got) == 10)
            assert [rx.raw for rx in got] == frames
            assert all(rx.peer == path for rx in got)
            out = b"".join(hb(MavlinkPacker(1, 191), 3))
            for f in (out[:50], out[50:]):
                assert link.send(f)
            buf = b""
            os.set_blocking(master, False)
            end = time.monotonic() + 2
            while len(buf) < len(out) and time.monotonic() < end:
                try:
                    buf += os.read(master, 4096)
                except BlockingIOError:
                    await asyncio.sleep(0.01)
            assert buf == out
        finally:
            # the device disappears: EIO on read, the link goes down and retries
            os.close(master)
            os.close(slave)
        assert await until(lambda: link.state == LinkState.DOWN)
        await asyncio.sleep(0.15)
        assert link.state == LinkState.DOWN and link.stats.disconnects == 1
        await link.close()
        assert link.state == LinkState.CLOSED

    run(main())


def test_raw_serial_link_carries_msp_frames():
    from synthair_companion.outputs.msp import MspV2Parser, encode_sensor_airspeed

    async def main():
        master, slave = os.openpty()
        got = []
        link = open_link(f"serial:{os.ttyname(slave)}:115200", raw=True, on_message=got.append)
        await link.start()
        try:
            assert await link.wait_up(2.0)
            frames = [encode_sensor_airspeed(100.0 + i, 20.0, i * 100) for i in range(5)]
            for f in frames:
                assert link.send(f)
            os.set_blocking(master, False)
            buf, end = b"", time.monotonic() + 2
            while len(buf) < 100 and time.monotonic() < end:
                try:
                    buf += os.read(master, 4096)
                except BlockingIOError:
                    await asyncio.sleep(0.01)
            assert buf == b"".join(frames)
            assert len(MspV2Parser().feed(buf)) == 5
            os.write(master, b"$X>\x00\x06\x1f\x00\x00\x00")  # a reply: counted, not parsed
            assert await until(lambda: link.stats.rx_bytes == 9)
            assert got == [] and link.stats.rx_frames == 0
        finally:
            await link.close()
            os.close(master)
            os.close(slave)

    run(main())


def test_serial_link_to_a_missing_device_stays_down():
    async def main():
        link = open_link("serial:/dev/does-not-exist-synthair:115200",
                         backoff=Backoff(0.02, 2.0, 0.05))
        await link.start()
        assert await until(lambda: link.state == LinkState.DOWN)
        assert not link.send(b"x")
        await link.close()

    run(main())


# --- signing ------------------------------------------------------------------------


def test_signing_key_file_formats(tmp_path):
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    hexf = tmp_path / "hex.key"
    hexf.write_text(KEY.hex().upper() + "\n")
    b64 = tmp_path / "b64.key"
    b64.write_text(base64.b64encode(KEY).decode() + "\n")
    url = tmp_path / "url.key"
    url.write_text(base64.urlsafe_b64encode(KEY).decode().rstrip("="))
    for p in (raw, hexf, b64, url):
        assert load_signing_key(p) == KEY
    for bad in (b"short", b"0" * 63, b"\xff" * 31, KEY.hex().encode() + b"00"):
        with pytest.raises(SigningKeyError):
            parse_signing_key(bad)
    with pytest.raises(SigningKeyError, match="missing.key"):
        load_signing_key(tmp_path / "missing.key")
    cfg = SigningConfig.from_file(hexf, reject_unsigned=True)
    assert cfg.key == KEY and cfg.reject_unsigned


def test_outgoing_frames_are_signed_and_verify_with_the_key():
    packer = MavlinkPacker(1, 191, secret_key=KEY, link_id=3, signing_clock=time.time)
    m = mavlink.MAVLink(None)
    frames = [packer.pack(m.heartbeat_encode(18, 8, 0, 0, 4, 3)) for _ in range(3)]
    assert all(f[2] & 0x01 for f in frames)  # MAVLINK_IFLAG_SIGNED
    good = new_parser()
    good.signing.secret_key = KEY
    good.signing.allow_unsigned_callback = lambda *_: False
    msgs = [good.decode(bytearray(f)) for f in frames]
    assert all(x._signed and x._link_id == 3 for x in msgs)
    assert [x.get_seq() for x in msgs] == [0, 1, 2]
    bad = new_parser()
    bad.signing.secret_key = WRONG_KEY
    bad.signing.allow_unsigned_callback = lambda *_: False
    with pytest.raises(mavlink.MAVError):
        bad.decode(bytearray(frames[0]))


def test_signed_links_accept_the_key_and_reject_the_rest():
    async def main():
        strict = open_link(
            "udpin:127.0.0.1:0", name="strict", signing=SigningConfig(KEY, reject_unsigned=True)
        )
        lenient = open_link("udpin:127.0.0.1:0", name="lenient",
                            signing=SigningConfig(KEY, reject_unsigned=False))
        got_strict, got_lenient = [], []
        strict.add_listener(got_strict.append)
        lenient.add_listener(got_lenient.append)
        await strict.start()
        await lenient.start()
        senders = {}
        for name, sig in (
            ("right", SigningConfig(KEY, link_id=1)),
            ("wrong", SigningConfig(WRONG_KEY, link_id=2)),
            ("none", None),
        ):
            for target in (strict, lenient):
                link = open_link(
                    f"udpout:127.0.0.1:{target.local_address[1]}", signing=sig, src_system=9
                )
                await link.start()
                senders[(name, target.name)] = link
        m = mavlink.MAVLink(None)
        for (_name, _t), link in senders.items():
            for _ in range(4):
                link.send_message(m.heartbeat_encode(1, 3, 0, 0, 4, 3))
            link.send_message(m.radio_status_encode(200, 190, 50, 40, 30, 0, 0))
        await until(lambda: strict.stats.rx_frames >= 5 and lenient.stats.rx_frames >= 10)
        await asyncio.sleep(0.05)

        # strict: the signed frames with the right key, plus unsigned RADIO_STATUS
        hbs = [rx for rx in got_strict if rx.msg.get_type() == "HEARTBEAT"]
        assert len(hbs) == 4 and all(rx.msg._signed for rx in hbs)
        radio = [rx for rx in got_strict if rx.msg.get_type() == "RADIO_STATUS"]
        assert len(radio) == 2  # signed one, and the unsigned one (SiK exception)
        assert strict.stats.bad_signature == 5  # wrong key, every frame
        assert strict.stats.unsigned_rejected == 4  # unsigned heartbeats
        # lenient: unsigned accepted, a wrong signature still refused
        assert lenient.stats.rx_frames == 10
        assert lenient.stats.bad_signature == 5 and lenient.stats.unsigned_rejected == 0
        assert sum(1 for rx in got_lenient if rx.msg._signed) == 5
        for link in (*senders.values(), strict, lenient):
            await link.close()

    run(main())


def test_a_replayed_signed_frame_is_refused():
    async def main():
        server = open_link("udpin:127.0.0.1:0", signing=SigningConfig(KEY, reject_unsigned=True))
        await server.start()
        packer = MavlinkPacker(1, 1, secret_key=KEY, signing_clock=time.time)
        frame = hb(packer)[0]
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s2 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.sendto(frame, server.local_address)
            assert await until(lambda: server.stats.rx_frames == 1)
            s.sendto(frame, server.local_address)  # same timestamp again
            s2.sendto(frame, server.local_address)  # and from another address
            assert await until(lambda: server.stats.bad_signature == 2)
        finally:
            s.close()
            s2.close()
        assert server.stats.rx_frames == 1
        await server.close()

    run(main())


# --- several links ------------------------------------------------------------------


def test_router_mirrors_autopilot_and_gcs_and_sends_ours_on_every_link():
    async def main():
        core = []
        ap_side = open_link("udpin:127.0.0.1:0", name="autopilot")
        gcs_side = open_link("udpin:127.0.0.1:0", name="gcs")
        router = Router([ap_side, gcs_side], on_message=core.append)
        router.mirror("autopilot", "gcs")
        await router.start()
        autopilot = open_link(f"udpout:127.0.0.1:{ap_side.local_address[1]}")
        gcs = open_link(f"udpout:127.0.0.1:{gcs_side.local_address[1]}")
        at_ap, at_gcs = [], []
        autopilot.add_listener(at_ap.append)
        gcs.add_listener(at_gcs.append)
        await autopilot.start()
        await gcs.start()

        ap_frames = hb(MavlinkPacker(1, 1), 6)
        autopilot.send(ap_frames[0])  # before the GCS is heard: not forwarded (no peer)
        assert await until(lambda: len(core) == 1)
        gcs_hb = hb(MavlinkPacker(255, 190))[0]
        gcs.send(gcs_hb)
        assert await until(lambda: len(at_ap) == 1)
        assert at_ap[0].raw == gcs_hb  # GCS -> autopilot
        for f in ap_frames[1:]:
            autopilot.send(f)
        assert await until(lambda: len(at_gcs) == 5)
        assert [rx.raw for rx in at_gcs] == ap_frames[1:]  # byte for byte
        assert len(core) == 7  # the core saw everything from both sides
        assert router.forwarded == {("autopilot", "gcs"): 5, ("gcs", "autopilot"): 1}
        assert gcs_side.stats.tx_dropped == 1

        router.set_source(1)
        m = mavlink.MAVLink(None)
        for _ in range(2):
            assert router.send_message(m.heartbeat_encode(18, 8, 0, 0, 4, 3)) == 2
        assert await until(lambda: len(at_ap) == 3 and len(at_gcs) == 7)
        ours = [rx.msg for rx in at_ap[1:]] + [rx.msg for rx in at_gcs[5:]]
        assert all((x.get_srcSystem(), x.get_srcComponent()) == (1, 191) for x in ours)
        assert [x.get_seq() for x in ours] == [0, 1, 0, 1]  # seq per link
        health = router.health()
        assert {h["name"] for h in health["links"]} == {"autopilot", "gcs"}
        await autopilot.close()
        await gcs.close()
        await router.close()

    run(main())


def test_messages_iterator_and_close_ends_it():
    async def main():
        server = open_link("udpin:127.0.0.1:0", queue_size=4)
        await server.start()
        client = open_link(f"udpout:127.0.0.1:{server.local_address[1]}")
        await client.start()
        seen = []

        async def consume():
            async for rx in server.messages():
                seen.append(rx.msg.get_seq())

        task = asyncio.create_task(consume())
        await asyncio.sleep(0)
        for f in hb(MavlinkPacker(1, 1), 3):
            client.send(f)
        assert await until(lambda: len(seen) == 3)
        await server.close()
        await asyncio.wait_for(task, 1.0)
        assert seen == [0, 1, 2]
        await client.close()

    run(main())


def test_kernel_udp_drops_are_read_and_shown_in_health():
    """A flood the event loop cannot read in time: the datagrams the kernel dropped
    (its receive buffer full) are counted from /proc/net/udp."""
    import os as _os

    if not _os.path.exists("/proc/net/udp"):
        pytest.skip("no /proc/net/udp here")

    async def main():
        link = open_link("udpin:127.0.0.1:0")
        await link.start()
        assert link.kernel_drops() == 0 and link.health()["kernel_drops"] == 0
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            payload = bytes(1200)
            for _ in range(20_000):  # 24 MB while the loop is not reading
                tx.sendto(payload, link.local_address)
        drops = link.kernel_drops()
        await link.close()
        return drops

    assert asyncio.run(main()) > 0
