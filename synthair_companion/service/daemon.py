"""The companion service behind ``synthair run``: it wires the MAVLink links
(:mod:`~synthair_companion.service.connections`), the MAVLink session with the
autopilot (:mod:`synthair_companion.mavlink.session`), the one monitored pipeline and
the outputs (:mod:`~synthair_companion.service.fanout`: STATUSTEXT alerts, AIRSPEED and
the rest, optionally MSP and Zenoh; the health report,
:mod:`~synthair_companion.service.health`; systemd notifications) together, and
carries out the session's actions. The protocol rules (which HEARTBEAT is the
autopilot, stream requests, heartbeat loss, reboots, stream rates) live in the
session, not here.

Data path (the hot path, synchronous, no task switch)::

    datagram -> Link (framing) -> Router -> Daemon._on_message -> Session.receive
        -> Decoder.decode -> MonitoredPipeline.feed -> pop_events -> Fanout.event
                                                        -> STATUSTEXT now
                                                     -> StepResult -> Fanout.step
                                                        -> RateScheduler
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

systemd notify (``Type=notify``): ``READY=1`` once the links are started and the
autopilot's HEARTBEAT has been seen; ``WATCHDOG=1`` every half ``WatchdogSec`` while
the pipeline is advancing (:func:`~synthair_companion.service.health.is_advancing`);
``STOPPING=1`` when the shutdown begins (SIGTERM/SIGINT, ``--duration``).
"""

from __future__ import annotations

import asyncio
import gc
import json
import logging
import time
from collections import deque
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any

from synthair_companion import compiled
from synthair_companion.core import samples as S
from synthair_companion.core.pipeline import StepResult
from synthair_companion.links import Link, LinkState, Received, Router
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.encode import MAV_STATE_ACTIVE, MAV_STATE_STANDBY
from synthair_companion.mavlink.session import (
    NOTICE,
    Action,
    AutopilotFound,
    AutopilotInfo,
    Deliver,
    LogLine,
    Notice,
    SendMessage,
    Session,
    SessionConfig,
)
from synthair_companion.mavlink.signing import SigningConfig, key_file_warning
from synthair_companion.monitors.events import Event
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.outputs.csv_writer import COLUMNS
from synthair_companion.service.connections import open_mavlink_links, open_msp_link
from synthair_companion.service.fanout import Fanout
from synthair_companion.service.files import AppendFile
from synthair_companion.service.health import (
    COUNTER_OF,
    COUNTERS,
    InputState,
    compact_health,
    counters_summary,
    health_report,
    is_advancing,
    note_arrival,
)
from synthair_companion.service.notify import Notifier, watchdog_interval
from synthair_companion.service.trace import Trace, stamp_datagrams
from synthair_companion.service.warmup import prime_compiled_paths
from synthair_companion.settings.profile import Profile
from synthair_companion.settings.service import ServiceConfig

log = logging.getLogger("synthair.daemon")


#: How many handler exceptions are logged with a traceback (all are counted).
WILDCARD_HOSTS = frozenset(("0.0.0.0", "::", ""))  # bind addresses of every interface
#: Frames refused by the signing policy are logged at most once per this [s]; heard
#: nothing else for this long, the daemon says so.
REJECTED_LOG_S = 10.0
_LOGGED_ERRORS = 10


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
        self.notifier = notifier if notifier is not None else Notifier()
        self.watchdog_s = watchdog_interval()
        m, sc = cfg.mavlink, cfg.streams
        #: the MAVLink session with the autopilot (identification, streams, loss, reboots)
        self.session = Session(SessionConfig(
            system_id=m.system_id, heartbeat_timeout_s=m.heartbeat_timeout_s,
            heartbeat_hz=out.heartbeat_hz, request_streams=sc.request,
            rates_hz=dict(sc.rates), ack_timeout_s=sc.ack_timeout_s,
            min_fraction=sc.min_fraction, window_s=sc.window_s, settle_s=sc.settle_s))
        self.inputs: dict[str, InputState] = {}
        self.counters: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        #: service notices (what was logged as a warning/notice), for tests and health
        self.notices: deque[tuple[float, str]] = deque(maxlen=200)
        self.ready = False
        self.last_step_wall: float | None = None
        self.last_sample_wall: float | None = None
        self.last_result: StepResult | None = None
        self.started_wall = clock()
        self._next_health = 0.0
        self._next_watchdog = 0.0
        self._next_zenoh_health = 0.0
        #: at the last look at the refused frames: time, bad signatures, unsigned
        #: refused, accepted frames, and whether "only rejected frames" was said
        self._rejected_seen: list = [clock(), 0, 0, 0, False]
        #: the --record and --events files (their write errors are in health)
        self.record, self.events_out = record, events_out
        self._links: list[Link] = []
        self.router = Router(on_message=self._on_message)
        #: where each event and step goes (STATUSTEXT, AIRSPEED..., files, Zenoh, hooks)
        self.fanout = Fanout(out, self.router, self.session, self.monitor, self.decoder,
                             self.counters, self._notice, record=record,
                             events_out=events_out)
        #: hooks (see the class doc), kept by the fan-out
        self.on_step: list[Callable[[StepResult, Received], None]] = self.fanout.on_step
        self.on_event: list[Callable[[Event, Received, float], None]] = self.fanout.on_event
        self.msp: Link | None = None
        self._tasks: list[asyncio.Task] = []
        self._build_links()

    @property
    def zenoh(self) -> Any:
        """The Zenoh publisher once started (None: disabled, unavailable, or waiting
        for the vehicle id); the fan-out publishes on it."""
        return self.fanout.zenoh

    @property
    def trace(self) -> Trace | None:
        """The latency trace (:meth:`enable_trace`), None when off."""
        return self.fanout.trace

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
        for link in open_mavlink_links(m, self.clock, self._signing()):
            link.add_state_listener(self._on_link_state)
            self.router.add(link)
            self._links.append(link)
        if m.mirror and len(self._links) > 1:
            for other in self._links[1:]:
                self.router.mirror(self._links[0], other)
        self.msp = self.fanout.msp = open_msp_link(self.cfg.outputs, self.clock)

    async def start(self) -> None:
        """Open every link (a bind error propagates), start the housekeeping task and,
        when enabled, the Zenoh publisher. Under numba's JIT the kernels are compiled
        (or loaded from its cache) first, before any link delivers a message
        (warmup.py); compiled ahead of time they need nothing."""
        primed_s = prime_compiled_paths()
        if primed_s > 0.0:
            log.info("compiled kernels ready in %.1f s", primed_s)
        level = logging.INFO if compiled.KERNELS == "aot" else logging.WARNING
        log.log(level, "kernels: %s%s", compiled.DESCRIPTION, "" if compiled.KERNELS == "aot"
                else " (`synthair kernels --build` compiles them ahead of time)")
        await self.router.start()
        if self.msp is not None:
            await self.msp.start()
        if self.vehicle_id is not None:  # otherwise: once the autopilot identifies itself
            self.fanout.start_zenoh(self.cfg.zenoh, self.vehicle_id)
        # a long-running service: move what start-up allocated out of the cyclic
        # collector's sight, so full collections in flight stay short
        gc.collect()
        gc.freeze()
        self._tasks.append(asyncio.create_task(self._housekeeping(), name="synthair-house"))
        for lk in self._links:
            url = lk.url
            if url.kind in ("udpin", "tcpin") and url.host in WILDCARD_HOSTS:
                self._notice(logging.WARNING, f"link {lk.name} listens on every interface "
                             f"({url.host or '*'}): any host on the network may send it "
                             "frames; bind 127.0.0.1 or the autopilot's interface")
        self._notice(logging.INFO, "started: links " + ", ".join(
            f"{lk.name} ({lk.state})" for lk in self._links)
            + f"; profile {self.profile.vehicle.name!r}, estimator {self.estimator!r}")
        self.notifier.status("waiting for the autopilot HEARTBEAT")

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
        if self.fanout.events_out is not None:
            self.fanout.events_out.flush()
        self._notice(logging.INFO, "stopped: " + self.summary())
        self.notifier.close()

    async def __aenter__(self) -> Daemon:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def enable_trace(self) -> Trace:
        """Turn on latency tracing (benchmarks, :mod:`~synthair_companion.service.trace`):
        the entry of each UDP link's datagram callback and the hot path's edges."""
        trace = self.fanout.trace = Trace()
        stamp_datagrams(self._links, trace)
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
        self.counters["messages"] += 1
        actions = self.session.receive(rx.msg, rx.rx_time_s, rx.link.name, rx.peer)
        for a in actions:
            if isinstance(a, Deliver):  # the autopilot's frames: decode them
                for msg, rx_s in a.frames:
                    self._decode(msg, rx_s, rx, t_in)
            else:
                self._carry_out((a,))

    def _decode(self, msg, rx_s: float, rx: Received, t_in: int) -> None:
        """One frame of the autopilot, arrived at ``rx_s`` (``rx``: the datagram being
        handled now, which may have confirmed earlier frames)."""
        for s in self.decoder.decode(msg, rx_s):
            if isinstance(s, S.ReferenceWindSample):
                continue  # as offline: ArduPilot's own wind is a reference, not an input
            note_arrival(self.inputs, s, rx_s)
            self.last_sample_wall = rx_s
            res = self.monitor.feed(s)
            events = self.monitor.pop_events()
            if events:
                for ev in events:
                    self.fanout.event(ev, res or self.monitor.last_result, rx)
            if res is not None:
                self.counters["steps"] += 1
                self.last_step_wall = rx_s
                self.last_result = res
                self.fanout.step(res, rx, t_in)

    # ------------------------------------------------------------------ session
    @property
    def autopilot(self) -> AutopilotInfo | None:
        """The autopilot we follow (None until its HEARTBEAT)."""
        return self.session.autopilot

    def _carry_out(self, actions: Iterable[Action]) -> None:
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
                counter = COUNTER_OF.get(type(a))
                if counter is not None:
                    self.counters[counter] += 1

    def _autopilot_found(self, ap: AutopilotInfo) -> None:
        self.router.set_source(ap.system_id)
        if self.vehicle_id is None:
            self.vehicle_id = f"sysid{ap.system_id}"
            self.fanout.start_zenoh(self.cfg.zenoh, self.vehicle_id)
        if not self.ready:
            self.ready = True
            self.notifier.ready(f"following system {ap.system_id}")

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
        if now >= self._rejected_seen[0] + REJECTED_LOG_S:
            self._rejections(now)

    def _rejections(self, now: float) -> None:
        """Every REJECTED_LOG_S: the frames the signing policy refused since the last
        look (logged), and whether nothing else was heard (a wrong key, or an autopilot
        that does not sign: said once until a frame is accepted)."""
        bad = sum(lk.stats.bad_signature for lk in self._links)
        unsigned = sum(lk.stats.unsigned_rejected for lk in self._links)
        accepted = sum(lk.stats.rx_frames for lk in self._links)
        t0, bad0, unsigned0, accepted0, said = self._rejected_seen
        self._rejected_seen = [now, bad, unsigned, accepted, said]
        if bad == bad0 and unsigned == unsigned0:
            return
        text = (f"{bad - bad0} frames with a bad signature and {unsigned - unsigned0} "
                f"unsigned frames refused in {now - t0:.0f} s")
        if accepted == accepted0 and not said:
            self._rejected_seen[4] = True
            self._notice(logging.WARNING, f"only rejected frames for {now - t0:.0f} s: "
                         f"{text}; check the signing key, and that the autopilot signs "
                         "(mavlink.reject_unsigned = false accepts unsigned frames)")
        else:
            if accepted != accepted0:
                self._rejected_seen[4] = False
            log.warning("%s", text)

    def advancing(self, now: float) -> bool:
        """Whether the service deserves a WATCHDOG=1 ping (``health.is_advancing``)."""
        return is_advancing(self, now)

    # ------------------------------------------------------------------ health
    def health(self, now: float | None = None) -> dict[str, Any]:
        """Health as a JSON-ready dict (the Zenoh ``health`` payload shape)."""
        return health_report(self, self.clock() if now is None else now)

    def health_line(self, now: float) -> dict[str, Any]:
        """The compact health logged every ``health.log_interval_s``."""
        return compact_health(self.health(now))

    def summary(self) -> str:
        return counters_summary(self.counters)


def _file_error(text: str) -> None:
    log.error("%s", text)


def _file_recovered(text: str) -> None:
    log.log(NOTICE, "%s", text)


def open_record(path: Path | None) -> AppendFile | None:
    """The ``--record`` CSV (the columns of ``synthair process --out``), appended to: a
    restarted service goes on where the last run stopped. A file with other columns
    (another version's) is renamed ``NAME.N`` first, and a new one begun. A full disk
    is survived (service/files.py)."""
    if path is None:
        return None
    if path.exists() and path.stat().st_size > 0:
        with path.open() as fh:
            first = fh.readline().rstrip("\n")
        if first != ",".join(COLUMNS):
            n = 1
            while path.with_name(f"{path.name}.{n}").exists():
                n += 1
            path.rename(path.with_name(f"{path.name}.{n}"))
            log.warning("%s has other columns: kept as %s.%d, a new file begun", path,
                        path.name, n)
    return AppendFile(path, _file_error, _file_recovered)


def open_events(path: Path | None) -> AppendFile | None:
    """The ``--events`` JSONL, appended to, each event written as it happens (a full
    disk survived: service/files.py)."""
    return None if path is None else AppendFile(path, _file_error, _file_recovered)
