"""The companion service behind ``synthair run``: it wires the MAVLink links, the
MAVLink session with the autopilot (:mod:`synthair_companion.mavlink.session`), the one
monitored pipeline and the outputs (STATUSTEXT alerts, AIRSPEED and the rest, health,
systemd notifications, optionally MSP and Zenoh) together, and carries out the
session's actions. The protocol rules (which HEARTBEAT is the autopilot, stream
requests, heartbeat loss, reboots, stream rates) live in the session, not here.

Data path (the hot path, synchronous, no task switch)::

    datagram -> Link (framing) -> Router -> Daemon._on_message -> Session.receive
        -> Decoder.decode -> MonitoredPipeline.feed -> pop_events -> STATUSTEXT now
                                                     -> StepResult -> RateScheduler
                                                        -> AIRSPEED/NVF/WIND_COV/MSP

Every message of the followed autopilot is fed in arrival order, exactly as
:func:`synthair_companion.offline.process_tlog` feeds a log (``ReferenceWindSample``
skipped likewise), so identical bytes give identical estimates: the decoder's time
base depends only on the autopilot's clock, not on when the bytes arrived.

Times: the pipeline and the output schedule run on the step times (the autopilot's
clock on the epoch). Wall-clock things (``Session.tick``: our HEARTBEAT, heartbeat
loss, stream-request timeouts, stream-rate checks; health, watchdog) are in one
housekeeping task.

Never let one message kill the loop: an exception in the handler is logged (the first
few), counted in ``counters["handler_errors"]`` and the next message is processed.

Health and logs (journald-friendly): plain lines on stderr, each prefixed with a
syslog level ``<N>`` (``<3>`` error, ``<4>`` warning, ``<5>`` notice, ``<6>`` info,
``<7>`` debug) that journald turns into the PRIORITY field (``SyslogLevelPrefix=yes``
is systemd's default); see :class:`JournalFormatter`.

systemd notify (``Type=notify``): ``READY=1`` once the links are started and the
autopilot's HEARTBEAT has been seen; ``WATCHDOG=1`` every half ``WatchdogSec`` while
the pipeline is advancing, defined in :meth:`Daemon.advancing`; ``STOPPING=1`` when
the shutdown begins (SIGTERM/SIGINT, ``--duration``).
"""

from __future__ import annotations

import asyncio
import gc
import json
import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from synthair_companion.core import samples as S
from synthair_companion.core.pipeline import StepResult
from synthair_companion.links import (
    Link,
    LinkState,
    Received,
    Router,
    is_device_path,
    open_link,
)
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.encode import (
    MAV_STATE_ACTIVE,
    MAV_STATE_STANDBY,
    NVF_PITOT_FLT,
    OutputEncoder,
    Severity,
)
from synthair_companion.mavlink.session import (
    NOTICE,
    Action,
    AutopilotFound,
    AutopilotInfo,
    AutopilotLost,
    AutopilotRebooted,
    LogLine,
    Notice,
    SendMessage,
    Session,
    SessionConfig,
    StreamsFallback,
    StreamSlow,
    StreamsRequested,
)
from synthair_companion.mavlink.signing import SigningConfig, key_file_warning
from synthair_companion.monitors.events import Event
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.outputs.csv_writer import CsvWriter
from synthair_companion.outputs.mavlink_out import RateScheduler, StatusRateLimiter
from synthair_companion.service.alerts import event_text
from synthair_companion.service.notify import Notifier, watchdog_interval
from synthair_companion.service.warmup import prime_compiled_paths
from synthair_companion.settings.profile import Profile
from synthair_companion.settings.service import ServiceConfig

log = logging.getLogger("synthair.daemon")


def msp_link_url(port: str, baud: int) -> str:
    """The link URL of ``outputs.msp_port``: a serial device at ``baud``
    (``/dev/ttyS2`` -> ``serial:/dev/ttyS2:BAUD``), else the link URL it is
    (``tcp:HOST:PORT``, e.g. an ArduPilot SITL ``--serialN tcp:PORT``)."""
    text = port.strip()
    return f"serial:{text}:{baud}" if is_device_path(text) else text


#: Sample class -> input name in the health report.
_INPUT_OF: dict[type, str] = {
    S.ImuSample: "imu",
    S.AttitudeSample: "attitude",
    S.VelocitySample: "velocity",
    S.PitotSample: "pitot",
    S.AltitudeSample: "altitude",
    S.AirSample: "air",
    S.RpmSample: "rpm",
    S.SkewSample: "skew",
    S.LandedSample: "landed",
}
#: Session events the daemon counts, and the counter of each.
_COUNTER_OF: dict[type, str] = {
    AutopilotLost: "heartbeat_losses",
    AutopilotRebooted: "reboots",
    StreamsRequested: "stream_requests",
    StreamsFallback: "stream_fallbacks",
    StreamSlow: "slow_stream_reports",
}
#: How many handler exceptions are logged with a traceback (all are counted).
_LOGGED_ERRORS = 10


@dataclass
class InputState:
    last_rx: float | None = None
    arrivals: deque = field(default_factory=lambda: deque(maxlen=8192))


@dataclass
class Trace:
    """Latency instrumentation (:meth:`Daemon.enable_trace`), one entry per step that
    sent AIRSPEED, all ``time.perf_counter_ns()`` (CLOCK_MONOTONIC):

    - ``datagram_ns``: entry of the UDP link's datagram callback for the datagram that
      carried the step's completing message (before its framing);
    - ``arrive_ns``: when that message reached our listener (after framing);
    - ``sent_ns``: right after the AIRSPEED datagram was handed to the kernel (its
      NAMED_VALUE_FLOATs follow it).
    """

    datagram_ns: list[int] = field(default_factory=list)
    arrive_ns: list[int] = field(default_factory=list)
    sent_ns: list[int] = field(default_factory=list)
    raw: list[bytes] = field(default_factory=list)
    #: entry time of the datagram being processed now
    edge_ns: int = 0


class Daemon:
    """The service. ``await start()``, ``await run(stop)``, ``await close()``.

    Hooks for tests and tools (called synchronously from the hot path, exceptions
    counted and ignored): ``on_step(res, rx)``, ``on_event(event, rx, sent_monotonic)``.
    """

    def __init__(
        self,
        profile: Profile,
        cfg: ServiceConfig,
        *,
        estimator: str | None = None,
        clock: Callable[[], float] = time.time,
        notifier: Notifier | None = None,
        record: IO[str] | None = None,
        events_out: IO[str] | None = None,
    ) -> None:
        self.profile = profile
        self.cfg = cfg
        sysid = cfg.mavlink.system_id
        #: Zenoh vehicle id: configured, or sysid<N> (known now, or at the first heartbeat)
        self.vehicle_id: str | None = cfg.vehicle_id or (f"sysid{sysid}" if sysid else None)
        self.clock = clock
        self.estimator = profile.estimator_name(estimator or cfg.estimator)
        self.decoder = Decoder(profile.inputs, system_id=cfg.mavlink.system_id)
        self.monitor = MonitoredPipeline(profile, self.estimator, cfg.monitors)
        out = cfg.outputs
        self.encoder = OutputEncoder(airspeed_sensor_id=out.airspeed_sensor_id)
        self.scheduler = RateScheduler({"airspeed": out.airspeed_hz, "wind": out.wind_hz})
        self.limiter = StatusRateLimiter()
        self.notifier = notifier if notifier is not None else Notifier()
        self.watchdog_s = watchdog_interval()
        self.csv = CsvWriter(record, block_rows=1) if record is not None else None
        self.events_out = events_out
        self.on_step: list[Callable[[StepResult, Received], None]] = []
        self.on_event: list[Callable[[Event, Received, float], None]] = []
        self.trace: Trace | None = None
        m, sc = cfg.mavlink, cfg.streams
        #: the MAVLink session with the autopilot (identification, streams, loss, reboots)
        self.session = Session(SessionConfig(
            system_id=m.system_id, heartbeat_timeout_s=m.heartbeat_timeout_s,
            heartbeat_hz=out.heartbeat_hz, request_streams=sc.request,
            rates_hz=dict(sc.rates), ack_timeout_s=sc.ack_timeout_s,
            min_fraction=sc.min_fraction, window_s=sc.window_s, settle_s=sc.settle_s))
        self.inputs: dict[str, InputState] = {}
        self.counters: dict[str, int] = {
            "messages": 0, "steps": 0, "events": 0, "handler_errors": 0, "hook_errors": 0,
            "statustext_sent": 0, "airspeed_sent": 0, "wind_sent": 0, "heartbeat_sent": 0,
            "msp_sent": 0, "stream_requests": 0, "stream_fallbacks": 0, "reboots": 0,
            "heartbeat_losses": 0, "slow_stream_reports": 0,
        }
        #: service notices (what was logged as a warning/notice), for tests and health
        self.notices: deque[tuple[float, str]] = deque(maxlen=200)
        self.ready = False
        self.last_step_wall: float | None = None
        self.last_sample_wall: float | None = None
        self.last_result: StepResult | None = None
        self._started_wall = clock()
        self._next_health = 0.0
        self._next_watchdog = 0.0
        self._next_zenoh_health = 0.0
        self._fault_since: dict[str, float] = {}
        self._links: list[Link] = []
        self.router = Router(on_message=self._on_message)
        self.msp: Link | None = None
        self.zenoh = None
        self._tasks: list[asyncio.Task] = []
        self._build_links()

    # ------------------------------------------------------------------ set-up
    def _signing(self) -> SigningConfig | None:
        m = self.cfg.mavlink
        if m.signing_key_file is None:
            return None
        warn = key_file_warning(m.signing_key_file)
        if warn:
            log.warning("%s", warn)
        return SigningConfig.from_file(m.signing_key_file, link_id=m.signing_link_id,
                                       reject_unsigned=m.reject_unsigned, clock=self.clock)

    def _build_links(self) -> None:
        m = self.cfg.mavlink
        signing = self._signing()
        for i, url in enumerate(m.links):
            kwargs: dict[str, Any] = {"name": f"link{i}:{url}", "clock": self.clock,
                                      "signing": signing}
            if url.startswith(("udpin:", "udpout:")):
                kwargs["peer_timeout_s"] = m.peer_timeout_s
            link = open_link(url, **kwargs)
            link.add_state_listener(self._on_link_state)
            self.router.add(link)
            self._links.append(link)
        if m.mirror and len(self._links) > 1:
            for other in self._links[1:]:
                self.router.mirror(self._links[0], other)
        out = self.cfg.outputs
        if out.msp_port:
            self.msp = open_link(msp_link_url(out.msp_port, out.msp_baud), name="msp",
                                 raw=True, clock=self.clock)

    async def start(self) -> None:
        """Open every link (a bind error propagates), start the housekeeping task and,
        when enabled, the Zenoh publisher. The compiled kernels are compiled (or loaded
        from numba's cache) first, before any link delivers a message (warmup.py)."""
        primed_s = prime_compiled_paths()
        if primed_s > 0.0:
            log.info("compiled kernels ready in %.1f s", primed_s)
        await self.router.start()
        if self.msp is not None:
            await self.msp.start()
        if self.vehicle_id is not None:  # otherwise: once the autopilot identifies itself
            self._start_zenoh()
        # a long-running service: move what start-up allocated out of the cyclic
        # collector's sight, so full collections in flight stay short
        gc.collect()
        gc.freeze()
        self._tasks.append(asyncio.create_task(self._housekeeping(), name="synthair-house"))
        self._notice(logging.INFO, "started: links " + ", ".join(
            f"{lk.name} ({lk.state})" for lk in self._links)
            + f"; profile {self.profile.vehicle.name!r}, estimator {self.estimator!r}")
        self.notifier.status("waiting for the autopilot HEARTBEAT")

    def _start_zenoh(self) -> None:
        z = self.cfg.zenoh
        if not z.enabled:
            return
        try:
            from synthair_companion.outputs.zenoh_pub import ZenohPublisher
        except ImportError as exc:
            self._notice(logging.WARNING, f"zenoh enabled but unavailable: {exc}")
            return
        try:
            self.zenoh = ZenohPublisher(z, self.vehicle_id)
            self.zenoh.start()
        except Exception as exc:  # the MAVLink service runs on without zenoh
            self._notice(logging.WARNING, f"zenoh failed to start: {exc}")
            self.zenoh = None

    async def run(self, stop: asyncio.Event | None = None, duration_s: float | None = None) -> None:
        """Serve until ``stop`` is set or ``duration_s`` (wall) passed."""
        stop = stop or asyncio.Event()
        try:
            await asyncio.wait_for(stop.wait(), duration_s)
        except TimeoutError:
            pass

    async def close(self) -> None:
        """STOPPING=1, stop the tasks, close links, publisher and files."""
        self.notifier.stopping("shutting down")
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            try:
                await t
            except (asyncio.CancelledError, Exception):
                pass
        self._tasks.clear()
        await self.router.close()
        if self.msp is not None:
            await self.msp.close()
        if self.zenoh is not None:
            try:
                self.zenoh.close()
            except Exception:
                log.exception("closing zenoh")
        for fh in (self.events_out,):
            if fh is not None:
                fh.flush()
        self._notice(logging.INFO, "stopped: " + self.summary())
        self.notifier.close()

    async def __aenter__(self) -> Daemon:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def enable_trace(self) -> Trace:
        """Turn on latency tracing (benchmarks): stamps the entry of each UDP link's
        datagram callback (wrapping the link instance's ``on_datagram``; the links'
        code is unchanged) and the hot path's edges. Off by default: it costs a few
        clock reads per message."""
        trace = self.trace = Trace()
        for link in self._links:
            inner = getattr(link, "on_datagram", None)
            if inner is None:
                continue

            def stamped(data: bytes, addr: tuple, _inner=inner) -> None:
                trace.edge_ns = time.perf_counter_ns()
                _inner(data, addr)

            link.on_datagram = stamped  # type: ignore[attr-defined]
        return trace

    # ------------------------------------------------------------------ notices
    def _notice(self, level: int, text: str) -> None:
        self.notices.append((self.clock(), text))
        log.log(level, "%s", text)

    def _on_link_state(self, link: Link, old: LinkState, new: LinkState) -> None:
        if new in (LinkState.DOWN,) or (old == LinkState.UP and new == LinkState.LISTENING):
            self._notice(logging.WARNING, f"link {link.name} lost: {old} -> {new}")
        elif new == LinkState.UP:
            self._notice(NOTICE, f"link {link.name} up")

    # ------------------------------------------------------------------ hot path
    def _on_message(self, rx: Received) -> None:
        """One received message (synchronously from the link's datagram callback)."""
        t_in = time.perf_counter_ns() if self.trace is not None else 0
        try:
            self._handle(rx, t_in)
        except Exception:
            self.counters["handler_errors"] += 1
            if self.counters["handler_errors"] <= _LOGGED_ERRORS:
                log.exception("message %s from %s failed (counted, continuing)",
                              rx.msg.get_type(), rx.link.name)

    def _handle(self, rx: Received, t_in: int) -> None:
        msg = rx.msg
        self.counters["messages"] += 1
        actions = self.session.receive(msg, rx.rx_time_s, rx.link.name)
        if actions:
            self._carry_out(actions)
        samples = self.decoder.decode(msg, rx.rx_time_s)
        for s in samples:
            if isinstance(s, S.ReferenceWindSample):
                continue  # as offline: ArduPilot's own wind is a reference, not an input
            name = _INPUT_OF.get(type(s))
            if name is not None:
                inp = self.inputs.get(name)
                if inp is None:
                    inp = self.inputs[name] = InputState()
                inp.last_rx = rx.rx_time_s
                inp.arrivals.append(rx.rx_time_s)
            self.last_sample_wall = rx.rx_time_s
            res = self.monitor.feed(s)
            events = self.monitor.pop_events()
            if events:
                for ev in events:
                    self._event(ev, res or self.monitor.last_result, rx)
            if res is not None:
                self._step(res, rx, t_in)

    # ------------------------------------------------------------------ session
    @property
    def autopilot(self) -> AutopilotInfo | None:
        """The autopilot we follow (None until its HEARTBEAT)."""
        return self.session.autopilot

    def _carry_out(self, actions: list[Action]) -> None:
        """Execute the session's actions, in order."""
        for a in actions:
            if isinstance(a, SendMessage):
                if self.router.send_message(a.msg) and a.kind == "heartbeat":
                    self.counters["heartbeat_sent"] += 1
            elif isinstance(a, Notice):
                self._notice(a.level, a.text)
            elif isinstance(a, LogLine):
                log.info("%s", a.text)
            elif isinstance(a, AutopilotFound):
                self._autopilot_found(a.autopilot)
            else:
                counter = _COUNTER_OF.get(type(a))
                if counter is not None:
                    self.counters[counter] += 1

    def _autopilot_found(self, ap: AutopilotInfo) -> None:
        self.router.set_source(ap.system_id)
        if self.vehicle_id is None:
            self.vehicle_id = f"sysid{ap.system_id}"
            self._start_zenoh()
        if not self.ready:
            self.ready = True
            self.notifier.ready(f"following system {ap.system_id}")

    def _event(self, ev: Event, res: StepResult | None, rx: Received) -> None:
        self.counters["events"] += 1
        # Durations and the rate limiter run on the autopilot's sample clock, like the
        # limiter's poll(); ev.t_s is the reception time (the process rows' time base).
        t_ev = float(ev.detail.get("t_sample_s", ev.t_s))
        since = self._fault_since.pop(ev.kind, None)
        if ev.state == "detected":
            self._fault_since[ev.kind] = t_ev
        sev, text = event_text(ev, res, None if since is None else t_ev - since)
        for st in self.limiter.offer(ev.kind, t_ev, sev, text):
            self._send_statustext(st.severity, st.text)
        sent = time.monotonic()
        level = logging.CRITICAL if sev <= Severity.CRITICAL else (
            logging.WARNING if sev == Severity.WARNING else NOTICE)
        self._notice(level, f"event {ev.kind} {ev.state} ({ev.criterion}): {text}")
        if self.events_out is not None:
            self.events_out.write(ev.to_json() + "\n")
            self.events_out.flush()
        if self.zenoh is not None:
            try:
                from synthair_companion.outputs.payloads import event_payload

                self.zenoh.publish_event(event_payload(ev, self.vehicle_id))
            except Exception:
                self.counters["hook_errors"] += 1
        for hook in self.on_event:
            try:
                hook(ev, rx, sent)
            except Exception:
                self.counters["hook_errors"] += 1

    def _send_statustext(self, severity: int, text: str) -> None:
        if self.autopilot is None:
            return
        if self.router.send_messages(self.encoder.statustext(severity, text)):
            self.counters["statustext_sent"] += 1

    def _step(self, res: StepResult, rx: Received, t_in: int) -> None:
        self.counters["steps"] += 1
        self.last_step_wall = rx.rx_time_s
        self.last_result = res
        for st in self.limiter.poll(res.t_s):  # suppressed alerts whose turn came
            self._send_statustext(st.severity, st.text)
        due = self.scheduler.due(res.t_s)
        if due and self.autopilot is not None:
            if "airspeed" in due:
                sent_ns = self._send_airdata(res)
                tr = self.trace
                if tr is not None:
                    tr.sent_ns.append(sent_ns)
                    tr.arrive_ns.append(t_in)
                    tr.datagram_ns.append(tr.edge_ns or t_in)
                    tr.raw.append(rx.raw)
            if "wind" in due:
                msg = self.encoder.wind_cov(res.t_s, res.wind_ned_mps, res.wind_var)
                if self.router.send_message(msg):
                    self.counters["wind_sent"] += 1
        if self.csv is not None:
            self.csv.write(res)
        if self.zenoh is not None and due and "airspeed" in due:
            try:
                from synthair_companion.outputs.payloads import airdata_from_result

                self.zenoh.publish_airdata(airdata_from_result(res, self.vehicle_id))
            except Exception:
                self.counters["hook_errors"] += 1
        for hook in self.on_step:
            try:
                hook(res, rx)
            except Exception:
                self.counters["hook_errors"] += 1

    def _send_airdata(self, res: StepResult) -> int:
        """AIRSPEED, then the NAMED_VALUE_FLOATs (and MSP); returns perf_counter_ns
        right after AIRSPEED was handed to the kernel (0 when not tracing)."""
        pitot_failed = bool(self.monitor.state.get("pitot_fault"))
        resid = (res.pitot_tas_mps - res.airspeed_mps) if res.pitot_tas_mps is not None else None
        msgs = self.encoder.airdata(res.t_s, res.airspeed_mps, res.airspeed_sigma_mps,
                                    res.valid, resid, pitot_failed)
        if not self.cfg.outputs.lua_fault_flag:
            msgs = [m for m in msgs if getattr(m, "name", b"") not in (
                NVF_PITOT_FLT.encode(), NVF_PITOT_FLT)]
        if self.router.send_message(msgs[0]):
            self.counters["airspeed_sent"] += 1
        sent_ns = time.perf_counter_ns() if self.trace is not None else 0
        self.router.send_messages(msgs[1:])
        if self.msp is not None and res.valid:
            self._send_msp(res)
        return sent_ns

    def _send_msp(self, res: StepResult) -> None:
        from synthair_companion.outputs.msp import (
            diff_pressure_for_airspeed,
            encode_sensor_airspeed,
        )

        ratio = self.cfg.outputs.msp_ratio or self.decoder.pitot_ratio
        # MSP carries the differential pressure of an equivalent airspeed (the autopilot
        # multiplies its EAS by EAS2TAS): our true airspeed / EAS2TAS.
        eas = max(res.airspeed_mps, 0.0) / self.decoder.eas2tas_at(res.t_s)
        dp = diff_pressure_for_airspeed(eas, ratio)
        ms = int(self.encoder.time_boot_ms(res.t_s))
        assert self.msp is not None
        if self.msp.send(encode_sensor_airspeed(dp, None, ms)):
            self.counters["msp_sent"] += 1

    # ------------------------------------------------------------------ housekeeping
    async def _housekeeping(self) -> None:
        """Wall-clock duties, every 0.1 s: the session's tick (HEARTBEAT, heartbeat
        loss, stream checks), health line, watchdog. Each duty guarded: a failure is
        counted, never fatal."""
        while True:
            try:
                self._tick(self.clock())
            except Exception:
                self.counters["handler_errors"] += 1
                if self.counters["handler_errors"] <= _LOGGED_ERRORS:
                    log.exception("housekeeping failed (counted, continuing)")
            await asyncio.sleep(0.1)

    def _tick(self, now: float) -> None:
        valid = self.last_result is not None and self.last_result.valid
        actions = self.session.tick(now, MAV_STATE_ACTIVE if valid else MAV_STATE_STANDBY)
        if actions:
            self._carry_out(actions)
        hc = self.cfg.health
        if hc.log_interval_s > 0 and now >= self._next_health:
            if self._next_health > 0:
                log.info("health %s", json.dumps(self.health_line(now), separators=(",", ":")))
            self._next_health = now + hc.log_interval_s
        if self.zenoh is not None and now >= self._next_zenoh_health:
            self._next_zenoh_health = now + 1.0 / self.cfg.zenoh.health_hz
            try:
                self.zenoh.publish_health(self.health(now))
            except Exception:
                self.counters["hook_errors"] += 1
        if self.watchdog_s is not None and now >= self._next_watchdog:
            self._next_watchdog = now + self.watchdog_s / 2
            if self.advancing(now):
                self.notifier.watchdog()

    def advancing(self, now: float) -> bool:
        """Whether the service deserves a WATCHDOG=1 ping (the housekeeping task that
        asks is itself proof the event loop runs). False only when the pipeline is
        stuck: it has been stepping, samples keep arriving (within ``health.stale_s``),
        but no step came for ``health.stall_s``. A link that is idle but alive (no
        autopilot, or an autopilot on the ground with no filter steps yet) is not a
        fault of ours: restarting us would not help, so the ping continues."""
        hc = self.cfg.health
        if self.last_step_wall is None or self.last_sample_wall is None:
            return True
        samples_arriving = now - self.last_sample_wall <= hc.stale_s
        return not (samples_arriving and self.monitor.pipeline.running
                    and now - self.last_step_wall > hc.stall_s)

    # ------------------------------------------------------------------ health
    def health(self, now: float | None = None) -> dict[str, Any]:
        """Health as a JSON-ready dict (the Zenoh ``health`` payload shape)."""
        now = self.clock() if now is None else now
        window = self.cfg.streams.window_s
        inputs = {}
        for name, st in self.inputs.items():
            while st.arrivals and now - st.arrivals[0] > window:
                st.arrivals.popleft()
            age = None if st.last_rx is None else now - st.last_rx
            inputs[name] = {"age_s": age, "rate_hz": len(st.arrivals) / window,
                            "stale": age is None or age > self.cfg.health.stale_s}
        links = {}
        bad = 0
        for lk in self._links:
            h = lk.health()
            bad += int(h.get("bad_frames", 0) or 0)
            links[lk.name] = {"state": h["state"], "counters": {
                k: v for k, v in h.items() if isinstance(v, int | float) and not isinstance(
                    v, bool)}}
        res = self.last_result
        ap = self.autopilot
        return {
            "t_s": now,
            "vehicle_id": self.vehicle_id,
            "uptime_s": now - self._started_wall,
            "ready": self.ready,
            "autopilot": None if ap is None else {
                "system_id": ap.system_id, "component_id": ap.component_id,
                "autopilot": ap.autopilot, "type": ap.vehicle_type,
                "heartbeat_age_s": now - ap.last_heartbeat, "lost": ap.lost,
                "losses": ap.losses, "reboots": ap.reboots},
            "inputs": inputs,
            "streams": self.session.stream_rates(now),
            "links": links,
            "counters": {**self.counters, "bad_frames": bad,
                         "rejected_samples": sum(self.decoder.stats.rejected.values()),
                         "foreign_system": self.decoder.stats.foreign_system,
                         "statustext_suppressed": self.limiter.suppressed},
            "rejected": dict(self.decoder.stats.rejected),
            "estimator": {
                "running": bool(self.monitor.pipeline.running),
                "converged": bool(res is not None and res.valid and not res.converging),
                "steps": self.counters["steps"],
                "airspeed_mps": None if res is None else res.airspeed_mps,
                "airspeed_sigma_mps": None if res is None else res.airspeed_sigma_mps,
                "faults": dict(self.monitor.state),
                # GNSS innovation alarms put down to the force model (Table 4 isolation)
                "gnss_alarms_withheld": self.monitor.gnss_alarms_withheld},
        }

    def health_line(self, now: float) -> dict[str, Any]:
        """The compact health logged every ``health.log_interval_s``."""
        h = self.health(now)
        c = h["counters"]
        return {
            "ap": None if h["autopilot"] is None else {
                k: h["autopilot"][k] for k in ("system_id", "lost", "reboots")},
            "links": {n: v["state"] for n, v in h["links"].items()},
            "inputs": {n: [round(v["age_s"], 2) if v["age_s"] is not None else None,
                           round(v["rate_hz"], 1)] for n, v in h["inputs"].items()},
            "slow": [n for n, v in h["streams"].items() if v["slow"]],
            "est": {k: h["estimator"][k] for k in ("running", "converged", "steps")},
            "faults": [k for k, v in h["estimator"]["faults"].items() if v],
            "counters": {k: c[k] for k in ("messages", "bad_frames", "rejected_samples",
                                          "handler_errors", "statustext_sent")},
        }

    def summary(self) -> str:
        c = self.counters
        return (f"{c['messages']} messages, {c['steps']} steps, {c['events']} events, "
                f"{c['statustext_sent']} STATUSTEXT, {c['airspeed_sent']} AIRSPEED, "
                f"{c['handler_errors']} handler errors")


def open_record(path: Path | None) -> IO[str] | None:
    """A CSV file for ``--record`` (same columns as ``synthair process --out``)."""
    if path is None:
        return None
    path.parent.mkdir(parents=True, exist_ok=True)
    return path.open("w")
