"""Live mode: the simulated autopilot on a UDP link, like an ArduPilot SITL.

``udpout:HOST:PORT`` sends to HOST:PORT (from an ephemeral port, where replies come
back); ``udpin:HOST:PORT`` (or ``udp:``) binds HOST:PORT and sends to whoever sent the
last datagram (nothing is sent before a peer has spoken), as mavutil does.

The flight runs at ``speed`` x real time (0 or less: as fast as possible) with the
sim clock mapped onto the wall clock at start; message timestamps stay on the
simulation's own time base. The streamer understands what an autopilot's stream
scheduler does and ignores the rest:

* COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL (511): param1 message id, param2
  interval [us] (-1 off, 0 default); COMMAND_ACK ACCEPTED, or DENIED for a message
  this autopilot does not send;
* MAV_CMD_GET_MESSAGE_INTERVAL (510): MESSAGE_INTERVAL + ACK; MAV_CMD_REQUEST_MESSAGE
  (512): the message once at the next step + ACK;
* other COMMAND_LONGs addressed to it: COMMAND_ACK UNSUPPORTED;
* REQUEST_DATA_STREAM: the rate of the messages of that (legacy ArduPilot) stream
  group, no reply;
* anything else, other targets and bad frames: ignored.

Use :func:`stream_live` in an asyncio program, or :func:`run_live` (blocking, for a
thread) elsewhere.
"""

from __future__ import annotations

import asyncio
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from synthair_companion.mavlink.dialect import mavlink, new_parser
from synthair_companion.mavlink.tlog import write_record
from synthair_companion.sim.engine import Simulation

M = mavlink
CMD_SET_MESSAGE_INTERVAL = M.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
CMD_GET_MESSAGE_INTERVAL = M.MAV_CMD_GET_MESSAGE_INTERVAL  # 510
CMD_REQUEST_MESSAGE = M.MAV_CMD_REQUEST_MESSAGE  # 512


@dataclass
class LiveStats:
    frames_sent: int = 0
    bytes_sent: int = 0
    datagrams_received: int = 0
    commands: dict[int, int] = field(default_factory=dict)
    acks_sent: int = 0
    stream_requests: int = 0
    sim_time_s: float = 0.0
    peer: tuple[str, int] | None = None


def parse_udp_url(url: str) -> tuple[str, str, int]:
    """("out" | "in", host, port) from ``udpout:H:P`` / ``udpin:H:P`` / ``udp:H:P``."""
    try:
        kind, rest = url.split(":", 1)
        host, port_s = rest.rsplit(":", 1)
        port = int(port_s)
    except ValueError:
        raise ValueError(f"UDP URL {url!r}: expected udpout:HOST:PORT or udpin:HOST:PORT"
                         ) from None
    kind = kind.lower()
    if kind not in ("udpout", "udpin", "udp"):
        raise ValueError(f"UDP URL {url!r}: scheme must be udpout, udpin or udp")
    if not 0 < port < 65536:
        raise ValueError(f"UDP URL {url!r}: port out of range")
    return ("out" if kind == "udpout" else "in"), host or "127.0.0.1", port


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, streamer: _Streamer):
        self.s = streamer

    def datagram_received(self, data: bytes, addr) -> None:
        self.s.on_datagram(data, addr)

    def error_received(self, exc) -> None:  # ICMP port unreachable on udpout: keep going
        pass


class _Streamer:
    def __init__(self, sim: Simulation, mode: str, addr: tuple[str, int], stats: LiveStats):
        self.sim = sim
        self.mode = mode
        self.peer = addr if mode == "out" else None
        self.stats = stats
        self.transport: asyncio.DatagramTransport | None = None
        self.parser = new_parser(255, 190)
        self.pending_once: list[str] = []

    # ------------------------------------------------------------------ sending
    def send(self, frame: bytes) -> None:
        if self.transport is None or self.peer is None:
            return
        self.transport.sendto(frame, self.peer)
        self.stats.frames_sent += 1
        self.stats.bytes_sent += len(frame)

    def _ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        tel = self.sim.telemetry
        msg = tel.mav.command_ack_encode(command, result, 0, 0, src[0], src[1])
        self.send(tel.frame(msg))
        self.stats.acks_sent += 1

    # ------------------------------------------------------------------ receiving
    def on_datagram(self, data: bytes, addr) -> None:
        self.stats.datagrams_received += 1
        if self.mode == "in":
            self.peer = addr
            self.stats.peer = addr
        try:
            msgs = self.parser.parse_buffer(data) or []
        except M.MAVError:
            return
        for msg in msgs:
            try:
                self._handle(msg)
            except (ValueError, TypeError, OverflowError):
                continue  # a malformed request is ignored, as an autopilot would

    def _handle(self, msg) -> None:
        mtype = msg.get_type()
        tel = self.sim.telemetry
        sysid = tel.mav.srcSystem
        hdr = msg.get_header()
        src = (hdr.srcSystem, hdr.srcComponent)
        now = self.sim.t
        if mtype == "COMMAND_LONG":
            if msg.target_system not in (0, sysid) or msg.target_component not in (0, 1):
                return
            cmd = int(msg.command)
            self.stats.commands[cmd] = self.stats.commands.get(cmd, 0) + 1
            if cmd == CMD_SET_MESSAGE_INTERVAL:
                ok = tel.set_interval(int(msg.param1), float(msg.param2), now)
                self._ack(cmd, M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED, src)
            elif cmd == CMD_GET_MESSAGE_INTERVAL:
                iv = tel.get_interval_us(int(msg.param1))
                if iv is None:
                    self._ack(cmd, M.MAV_RESULT_DENIED, src)
                    return
                self.send(tel.frame(tel.mav.message_interval_encode(int(msg.param1), int(iv))))
                self._ack(cmd, M.MAV_RESULT_ACCEPTED, src)
            elif cmd == CMD_REQUEST_MESSAGE:
                from synthair_companion.sim.telemetry import NAME

                name = NAME.get(int(msg.param1))
                if name is None or name not in tel.interval:
                    self._ack(cmd, M.MAV_RESULT_DENIED, src)
                    return
                self.pending_once.append(name)
                self._ack(cmd, M.MAV_RESULT_ACCEPTED, src)
            else:
                self._ack(cmd, M.MAV_RESULT_UNSUPPORTED, src)
        elif mtype == "REQUEST_DATA_STREAM":
            if msg.target_system not in (0, sysid):
                return
            self.stats.stream_requests += 1
            tel.set_stream_rate(int(msg.req_stream_id), float(msg.req_message_rate),
                                bool(msg.start_stop), now)


async def stream_live(
    sim: Simulation,
    url: str,
    speed: float = 1.0,
    stop_event: asyncio.Event | None = None,
    tlog_path: str | Path | None = None,
    stats: LiveStats | None = None,
) -> LiveStats:
    """Stream ``sim`` on ``url`` until its duration ends or ``stop_event`` is set.
    ``tlog_path``: also record what was sent (tlog). Returns the counters."""
    mode, host, port = parse_udp_url(url)
    stats = stats if stats is not None else LiveStats()
    loop = asyncio.get_running_loop()
    st = _Streamer(sim, mode, (host, port), stats)
    if mode == "out":
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Protocol(st), remote_addr=None, local_addr=("0.0.0.0", 0))
    else:
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Protocol(st), local_addr=(host, port))
    st.transport = transport
    tlog = open(tlog_path, "wb") if tlog_path is not None else None
    wall0 = time.monotonic()
    epoch0 = time.time()
    sim_t0 = sim.t
    steps = 0
    try:
        for rx_s, frames in sim.steps():
            if stop_event is not None and stop_event.is_set():
                break
            t_sim = rx_s - sim.cfg.t0_epoch
            if speed > 0:
                delay = wall0 + (t_sim - sim_t0) / speed - time.monotonic()
                if delay > 0:
                    await asyncio.sleep(delay)
                elif steps % 50 == 0:
                    await asyncio.sleep(0)
            elif steps % 50 == 0:
                await asyncio.sleep(0)
            steps += 1
            if st.pending_once:
                for name in st.pending_once:
                    fr = sim.telemetry.pack(name, sim.snap)
                    if fr is not None:
                        frames = [*frames, fr]
                st.pending_once.clear()
            for fr in frames:
                st.send(fr)
                if tlog is not None:
                    # Live recordings carry the wall clock, as a GCS tlog would.
                    write_record(tlog, epoch0 + (t_sim - sim_t0) / (speed if speed > 0 else 1),
                                 fr)
            stats.sim_time_s = t_sim
    finally:
        transport.close()
        if tlog is not None:
            tlog.close()
    return stats


def run_live(
    sim: Simulation,
    url: str,
    speed: float = 1.0,
    stop: threading.Event | None = None,
    tlog_path: str | Path | None = None,
    stats: LiveStats | None = None,
) -> LiveStats:
    """Blocking wrapper of :func:`stream_live` (for a thread): ``stop`` is a
    threading.Event polled every 50 ms."""

    async def main() -> LiveStats:
        ev = asyncio.Event()

        async def watch() -> None:
            while not ev.is_set():
                if stop is not None and stop.is_set():
                    ev.set()
                    return
                await asyncio.sleep(0.05)

        w = asyncio.create_task(watch())
        try:
            return await stream_live(sim, url, speed, ev, tlog_path, stats)
        finally:
            ev.set()
            await w

    return asyncio.run(main())
