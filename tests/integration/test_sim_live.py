"""Live mode: the simulator as a SITL-like autopilot on UDP loopback (bounded in time)."""

from __future__ import annotations

import socket
import threading
import time

from synthair_companion.mavlink.dialect import mavlink, new_parser
from synthair_companion.sim import SimConfig, Simulation
from synthair_companion.sim.live import LiveStats, run_live

M = mavlink


class _Gcs:
    """A minimal ground station on a UDP socket: collects messages, sends requests."""

    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.sock.settimeout(0.05)
        self.parser = new_parser(255, 190)
        self.msgs: list = []
        self.peer = None

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            self.peer = addr
            self.msgs.extend(self.parser.parse_buffer(data) or [])

    def send(self, msg, to=None) -> None:
        self.sock.sendto(msg.pack(self.parser), to or self.peer)
        self.parser.seq = (self.parser.seq + 1) % 256

    def wait_for(self, pred, timeout: float = 3.0):
        end = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < end:
            for m in self.msgs[seen:]:
                if pred(m):
                    return m
            seen = len(self.msgs)
            self.pump(0.05)
        return None


def _imu_rate(msgs, start_us: int, end_us: int) -> float:
    n = sum(1 for m in msgs if m.get_type() == "HIGHRES_IMU" and start_us <= m.time_usec < end_us)
    return n / ((end_us - start_us) * 1e-6)


def test_live_udpout_answers_set_message_interval_and_stream_requests():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    gcs = _Gcs(sock)
    sim = Simulation(SimConfig("vsqp-hover-wind", seed=1, duration_s=60.0))
    stop = threading.Event()
    stats = LiveStats()
    th = threading.Thread(target=run_live, args=(sim, f"udpout:127.0.0.1:{port}", 5.0, stop),
                          kwargs={"stats": stats}, daemon=True)
    t_start = time.monotonic()
    th.start()
    try:
        hb = gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT")
        assert hb is not None and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        gcs.pump(0.5)
        # Garbage and messages it does not understand are ignored.
        gcs.sock.sendto(b"\xfd\x09garbage-not-mavlink", gcs.peer)
        gcs.send(gcs.parser.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        # SET_MESSAGE_INTERVAL: HIGHRES_IMU to 5 Hz.
        gcs.send(gcs.parser.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                M.MAVLINK_MSG_ID_HIGHRES_IMU, 200_000,
                                                0, 0, 0, 0, 0))
        ack = gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK"
                           and m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        t_ack = max(m.time_usec for m in gcs.msgs if m.get_type() == "HIGHRES_IMU")
        # A message it does not send: DENIED; an unknown command: UNSUPPORTED.
        gcs.send(gcs.parser.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                M.MAVLINK_MSG_ID_WIND_COV, 100_000,
                                                0, 0, 0, 0, 0))
        gcs.send(gcs.parser.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                1, 0, 0, 0, 0, 0, 0))
        denied = gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK"
                              and m.result == M.MAV_RESULT_DENIED)
        unsup = gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK"
                             and m.command == M.MAV_CMD_COMPONENT_ARM_DISARM)
        assert denied is not None and unsup is not None
        assert unsup.result == M.MAV_RESULT_UNSUPPORTED
        # REQUEST_DATA_STREAM EXTRA1 (ATTITUDE) at 2 Hz.
        gcs.send(gcs.parser.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA1, 2, 1))
        gcs.pump(1.2)  # 6 s of simulated flight at 5x
        t_end = max(m.time_usec for m in gcs.msgs if m.get_type() == "HIGHRES_IMU")
        before = _imu_rate(gcs.msgs, 1_000_000, t_ack - 300_000)
        after = _imu_rate(gcs.msgs, t_ack + 400_000, t_end)
        assert 45.0 <= before <= 55.0
        assert 4.0 <= after <= 6.0
        att = [m.time_boot_ms for m in gcs.msgs if m.get_type() == "ATTITUDE"]
        late = [t for t in att if t > att[-1] - 3000]
        assert len(late) <= 8  # ~2 Hz over the last 3 s instead of 150
        assert stats.stream_requests == 1 and stats.acks_sent == 3
        # Real time x5: the simulated clock advances about 5 s per wall second.
        wall = time.monotonic() - t_start
        sim_s = t_end * 1e-6
        assert 3.0 * wall < sim_s < 6.0 * wall
    finally:
        stop.set()
        th.join(timeout=5.0)
        sock.close()
    assert not th.is_alive()


def test_live_udpin_waits_for_a_peer_then_streams():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    sim = Simulation(SimConfig("fixedwing-straight", seed=1, duration_s=30.0))
    stop = threading.Event()
    stats = LiveStats()
    th = threading.Thread(target=run_live, args=(sim, f"udpin:127.0.0.1:{port}", 10.0, stop),
                          kwargs={"stats": stats}, daemon=True)
    th.start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs = _Gcs(sock)
    try:
        time.sleep(0.3)
        assert stats.frames_sent == 0  # nobody to send to yet
        target = ("127.0.0.1", port)
        gcs.send(gcs.parser.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0),
                 to=target)
        gpi = gcs.wait_for(lambda m: m.get_type() == "GLOBAL_POSITION_INT")
        assert gpi is not None and stats.frames_sent > 0 and stats.peer is not None
    finally:
        stop.set()
        th.join(timeout=5.0)
        sock.close()
    assert not th.is_alive()
