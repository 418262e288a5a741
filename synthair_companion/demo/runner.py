"""The demo's orchestration, one asyncio loop on loopback only:

* the simulator (:func:`synthair_companion.sim.live.stream_live`) is the autopilot:
  it sends to the daemon's ``udpin`` link and answers its stream requests;
* the daemon (:class:`synthair_companion.service.daemon.Daemon`) is built from the
  same configuration ``synthair run`` builds (:func:`synthair_companion.commands.run.
  build_config`), with a second link ``udpout`` to a ground station;
* the ground station (:class:`GcsListener`) receives everything the daemon sends and
  keeps the STATUSTEXTs; it sends a GCS HEARTBEAT every second, as a GCS does;
* a Zenoh subscriber (:class:`ZenohListener`) connects to the daemon's listen endpoint
  and counts what it receives.

The truth rows are collected while streaming (the simulator's truth sink) and written
to ``truth.csv``; every filter step and fault event is collected through the daemon's
``on_step`` / ``on_event`` hooks.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from synthair_companion.core.pipeline import StepResult
from synthair_companion.demo.status import StatusLine, status_text
from synthair_companion.mavlink.dialect import mavlink, new_parser
from synthair_companion.monitors.events import Event
from synthair_companion.settings.profile import Profile
from synthair_companion.settings.service import ServiceConfig
from synthair_companion.sim.config import SimConfig, format_truth_row, truth_header
from synthair_companion.sim.engine import Simulation
from synthair_companion.sim.live import LiveStats, stream_live

M = mavlink
#: After the flight: wait this long for the last outputs to arrive [s].
TAIL_S = 0.5
#: Bound on waiting for the Zenoh subscriber's declaration to reach the publisher [s].
ZENOH_MATCH_S = 3.0


class DemoError(Exception):
    """A failure of the demo's set-up (a port in use, ...): exit code 1."""


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """An ephemeral port on 127.0.0.1 that is free now (UDP or TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def severity_name(sev: int) -> str:
    """``CRITICAL`` for MAV_SEVERITY_CRITICAL, etc."""
    entry = M.enums.get("MAV_SEVERITY", {}).get(int(sev))
    return entry.name.replace("MAV_SEVERITY_", "") if entry is not None else str(sev)


@dataclass
class ReceivedText:
    """A STATUSTEXT as the ground station received it."""

    sim_t_s: float  #: simulation time when it arrived [s from the flight start]
    wall_s: float  #: monotonic arrival time
    severity: int
    text: str


class GcsListener(asyncio.DatagramProtocol):
    """A minimal ground station on the daemon's mirror-less second link."""

    def __init__(self, on_text: Callable[[int, str], None]) -> None:
        self.on_text = on_text
        self.parser = new_parser(255, 190)
        self.transport: asyncio.DatagramTransport | None = None
        self.peer: tuple[str, int] | None = None
        self.datagrams = 0
        self.messages: dict[str, int] = {}
        self._parts: dict[int, list[str]] = {}

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        """Keep the transport (to send our HEARTBEAT)."""
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        """Parse what the daemon sent; join MAVLink2 STATUSTEXT chunks as a GCS does."""
        self.peer = addr
        self.datagrams += 1
        try:
            msgs = self.parser.parse_buffer(data) or []
        except M.MAVError:
            return
        for m in msgs:
            mtype = m.get_type()
            self.messages[mtype] = self.messages.get(mtype, 0) + 1
            if mtype != "STATUSTEXT":
                continue
            text = m.text if isinstance(m.text, str) else bytes(m.text).decode(errors="replace")
            chunk_id = int(getattr(m, "id", 0) or 0)
            if chunk_id == 0:
                self.on_text(int(m.severity), text)
                continue
            self._parts.setdefault(chunk_id, []).append(text)
            if len(text) < 50:
                self.on_text(int(m.severity), "".join(self._parts.pop(chunk_id)))

    def error_received(self, exc: Exception) -> None:
        """ICMP errors on loopback (the daemon gone): ignored."""

    def heartbeat(self) -> None:
        """Our GCS HEARTBEAT to the daemon (once it has spoken to us)."""
        if self.transport is None or self.peer is None:
            return
        msg = self.parser.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                           M.MAV_STATE_ACTIVE)
        self.transport.sendto(msg.pack(self.parser), self.peer)


class ZenohListener:
    """A Zenoh subscriber on ``<prefix>/**`` (peer, connecting to ``endpoint``, no
    scouting): counts samples per topic and keeps the event payloads. The callback
    runs on a zenoh thread; it only counts under a lock."""

    def __init__(self, endpoint: str, prefix: str) -> None:
        self.endpoint = endpoint
        self.prefix = prefix
        self.counts: dict[str, int] = {}
        self.events: list[dict[str, Any]] = []
        self.last_airdata: dict[str, Any] | None = None
        self._lock = threading.Lock()
        self._session: Any = None
        self._sub: Any = None

    def open(self) -> None:
        """Open the session and declare the subscriber (raises if zenoh is missing)."""
        import zenoh

        conf = {
            "mode": "peer",
            "connect": {"endpoints": [self.endpoint]},
            "listen": {"endpoints": []},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        }
        self._session = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
        self._sub = self._session.declare_subscriber(f"{self.prefix}/**", self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        topic = key.rsplit("/", 1)[-1]
        payload = None
        if topic in ("events", "airdata"):
            try:
                payload = json.loads(sample.payload.to_bytes())
            except ValueError:
                payload = None
        with self._lock:
            self.counts[topic] = self.counts.get(topic, 0) + 1
            if topic == "events" and payload is not None:
                self.events.append(payload)
            elif topic == "airdata" and payload is not None:
                self.last_airdata = payload

    def snapshot(self) -> dict[str, int]:
        """Samples received so far, per topic."""
        with self._lock:
            return dict(self.counts)

    def close(self) -> None:
        """Undeclare and close the session (a leftover session hangs at exit)."""
        if self._sub is not None:
            with contextlib.suppress(Exception):
                self._sub.undeclare()
            self._sub = None
        if self._session is not None:
            with contextlib.suppress(Exception):
                self._session.close()
            self._session = None


@dataclass
class DemoSetup:
    """Everything the run needs, decided before the loop starts."""

    sim_cfg: SimConfig
    profile: Profile
    service: ServiceConfig
    port: int
    gcs_sock: socket.socket
    speed: float
    out_dir: Path
    zenoh_endpoint: str | None


@dataclass
class DemoRun:
    """What one demo run collected (times of results/events on the truth's time base:
    the simulator's epoch ``t0_epoch`` + simulation time)."""

    results: list[StepResult] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    truth_rows: list[tuple] = field(default_factory=list)
    statustexts: list[ReceivedText] = field(default_factory=list)
    zenoh_counts: dict[str, int] = field(default_factory=dict)
    zenoh_events: list[dict[str, Any]] = field(default_factory=list)
    zenoh_error: str | None = None
    gcs_messages: dict[str, int] = field(default_factory=dict)
    daemon_counters: dict[str, int] = field(default_factory=dict)
    daemon_summary: str = ""
    sim_stats: LiveStats = field(default_factory=LiveStats)
    sim_duration_s: float = 0.0
    startup_s: float = 0.0
    flight_wall_s: float = 0.0
    interrupted: bool = False
    #: decoder offset (step time - autopilot boot time) [s]; None: no step
    time_offset_s: float | None = None


@contextlib.contextmanager
def log_to_file(path: Path, level: int = logging.INFO) -> Iterator[None]:
    """The daemon's log lines (journald format) to ``path`` instead of the terminal,
    restoring the loggers afterwards."""
    from synthair_companion.service.alerts import JournalFormatter

    path.parent.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(path, mode="w")
    handler.setFormatter(JournalFormatter("%(message)s"))
    saved = []
    for name in ("synthair", "synthair_companion"):
        lg = logging.getLogger(name)
        saved.append((lg, lg.handlers[:], lg.propagate, lg.level))
        lg.handlers[:] = [handler]
        lg.propagate = False
        lg.setLevel(level)
    try:
        yield
    finally:
        for lg, handlers, propagate, lvl in saved:
            lg.handlers[:] = handlers
            lg.propagate = propagate
            lg.setLevel(lvl)
        handler.close()


def _map_time(t_s: float, offset: float | None, t0_epoch: float) -> float:
    return t_s if offset is None else t0_epoch + (t_s - offset)


async def run_demo(setup: DemoSetup, stop: asyncio.Event, status: StatusLine) -> DemoRun:
    """Run the flight until it ends or ``stop`` is set; returns what was collected."""
    from synthair_companion.service.daemon import Daemon, open_record

    t_wall0 = time.monotonic()
    run = DemoRun()
    out = setup.out_dir
    out.mkdir(parents=True, exist_ok=True)
    truth_fh = (out / "truth.csv").open("w")
    truth_fh.write(truth_header() + "\n")

    def truth_sink(row: tuple) -> None:
        run.truth_rows.append(row)
        truth_fh.write(format_truth_row(row) + "\n")

    sim = Simulation(setup.sim_cfg, truth_sink=truth_sink)
    run.sim_duration_s = float(sim.duration_s)
    stats = run.sim_stats

    def on_text(sev: int, text: str) -> None:
        run.statustexts.append(ReceivedText(stats.sim_time_s, time.monotonic(), sev, text))
        status.message(f"  GCS <- STATUSTEXT {severity_name(sev):<8} t={stats.sim_time_s:6.1f} s"
                       f"  {text}")

    loop = asyncio.get_running_loop()
    gcs_transport, gcs = await loop.create_datagram_endpoint(
        lambda: GcsListener(on_text), sock=setup.gcs_sock)
    (out / "estimate.csv").unlink(missing_ok=True)  # this run's record, not appended to
    record_fh = open_record(out / "estimate.csv")
    events_fh = (out / "events.jsonl").open("w")
    daemon = Daemon(setup.profile, setup.service, record=record_fh, events_out=events_fh)
    raw_results: list[StepResult] = []
    raw_events: list[Event] = []
    daemon.on_step.append(lambda res, rx: raw_results.append(res))
    daemon.on_event.append(lambda ev, rx, sent: raw_events.append(ev))
    zl: ZenohListener | None = None
    tasks: list[asyncio.Task] = []
    started = False
    try:
        try:
            await daemon.start()
            started = True
        except OSError as exc:
            raise DemoError(f"cannot open the daemon's links (udpin:127.0.0.1:{setup.port}): "
                            f"{exc}") from exc
        if setup.zenoh_endpoint is not None:
            if daemon.zenoh is None:
                run.zenoh_error = "the daemon's Zenoh publisher did not start (see daemon.log)"
            else:
                zl = ZenohListener(setup.zenoh_endpoint,
                                   setup.service.zenoh.key_prefix(setup.service.vehicle_id))
                try:
                    zl.open()
                except Exception as exc:  # zenoh missing or refused: the demo goes on
                    run.zenoh_error = f"Zenoh subscriber failed: {exc}"
                    zl.close()
                    zl = None
                else:
                    end = time.monotonic() + ZENOH_MATCH_S
                    while not daemon.zenoh.matching("airdata") and time.monotonic() < end:
                        await asyncio.sleep(0.02)

        async def heartbeats() -> None:
            while True:
                gcs.heartbeat()
                await asyncio.sleep(1.0)

        tasks.append(asyncio.create_task(heartbeats(), name="demo-gcs-heartbeat"))
        run.startup_s = time.monotonic() - t_wall0
        t_flight0 = time.monotonic()
        stream = asyncio.create_task(
            stream_live(sim, f"udpout:127.0.0.1:{setup.port}", setup.speed, stop, stats=stats),
            name="demo-sim")
        tasks.append(stream)
        stopper = asyncio.create_task(stop.wait(), name="demo-stop")
        tasks.append(stopper)
        total = run.sim_duration_s
        while not stream.done():
            await asyncio.wait({stream, stopper}, timeout=status.interval_s
                               if status.tty else 0.5, return_when=asyncio.FIRST_COMPLETED)
            last = run.truth_rows[-1] if run.truth_rows else None
            status.update(status_text(
                stats.sim_time_s, total, last[9] if last else "-", last[1] if last else None,
                daemon.last_result, dict(daemon.monitor.state)))
        stream.result()  # a failure of the simulator propagates (after the clean-up)
        run.interrupted = stop.is_set()
        run.flight_wall_s = time.monotonic() - t_flight0
        if not run.interrupted:
            await asyncio.sleep(TAIL_S)
        status.finish()
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        if started:
            run.daemon_counters = dict(daemon.counters)
            run.daemon_summary = daemon.summary()
        await daemon.close()
        if zl is not None:
            await asyncio.sleep(0.1)  # the last samples in flight
            zl.close()
            run.zenoh_counts = zl.snapshot()
            run.zenoh_events = list(zl.events)
        gcs_transport.close()
        run.gcs_messages = dict(gcs.messages)
        for fh in (truth_fh, record_fh, events_fh):
            if fh is not None:
                fh.close()
    off = daemon.decoder.time_offset_s
    run.time_offset_s = off
    t0 = setup.sim_cfg.t0_epoch
    import dataclasses

    # StepResult.t_s is the sample time (the autopilot's clock on the epoch), rx_s the
    # wall clock of reception; an event is stamped with the reception time of its step.
    run.results = [dataclasses.replace(r, rx_s=_map_time(r.t_s, off, t0)) for r in raw_results]
    rx = np.array([r.rx_s for r in raw_results])
    ts = np.array([r.t_s for r in raw_results])
    run.events = []
    for e in raw_events:
        t_sample = e.detail.get("t_sample_s")
        if not isinstance(t_sample, int | float) and rx.size:
            t_sample = float(np.interp(e.t_s, rx, ts))
        t_ev = _map_time(float(t_sample), off, t0) if t_sample is not None else e.t_s
        run.events.append(dataclasses.replace(e, t_s=t_ev))
    return run
