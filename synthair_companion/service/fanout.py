"""Where the monitored pipeline's events and steps go: the outputs fan-out the daemon's
hot path calls, synchronously, for each of them.

- An event: a STATUSTEXT at once (the text of :mod:`synthair_companion.service.alerts`)
  through the per-fault rate limiter (``StatusRateLimiter``), a service notice, a line
  of the ``--events`` JSONL, Zenoh ``events``, the ``on_event`` hooks.
- A step: the rate-limited STATUSTEXTs whose turn came, then what the
  ``RateScheduler`` says is due at the step time: AIRSPEED with its NAMED_VALUE_FLOATs
  (and MSP while the estimate is valid), WIND_COV; the ``--record`` CSV row, Zenoh
  ``airdata`` (with each AIRSPEED), the ``on_step`` hooks.

MAVLink outputs wait for the autopilot: they speak as its system id. An exception of
Zenoh or of a hook is counted in ``counters["hook_errors"]``, never raised; without
Zenoh (not installed, or failing to start) the MAVLink outputs run on.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import IO, Any

from synthair_companion.core.pipeline import StepResult
from synthair_companion.links import Link, Received, Router
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.encode import NVF_PITOT_FLT, OutputEncoder, Severity
from synthair_companion.mavlink.session import NOTICE, Session
from synthair_companion.monitors.events import FAILED, Event
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.outputs.csv_writer import CsvWriter
from synthair_companion.outputs.mavlink_out import RateScheduler, StatusRateLimiter
from synthair_companion.service.alerts import event_text
from synthair_companion.service.trace import Trace
from synthair_companion.settings.service import OutputsSection
from synthair_companion.settings.zenoh import ZenohSection


class Fanout:
    """The outputs of one daemon. It shares the daemon's ``counters``, reads the
    session (is an autopilot followed?), the monitor (is the pitot failed?) and the
    decoder (the pitot ratio and EAS2TAS for MSP), and logs through ``notice(level,
    text)``. ``msp`` and ``trace`` are set by the daemon."""

    def __init__(
        self,
        cfg: OutputsSection,
        router: Router,
        session: Session,
        monitor: MonitoredPipeline,
        decoder: Decoder,
        counters: dict[str, int],
        notice: Callable[[int, str], None],
        *,
        record: IO[str] | None = None,
        events_out: IO[str] | None = None,
    ) -> None:
        self.cfg = cfg
        self.router = router
        self.session = session
        self.monitor = monitor
        self.decoder = decoder
        self.counters = counters
        self.notice = notice
        self.encoder = OutputEncoder(airspeed_sensor_id=cfg.airspeed_sensor_id)
        self.scheduler = RateScheduler({"airspeed": cfg.airspeed_hz, "wind": cfg.wind_hz})
        self.limiter = StatusRateLimiter()
        #: the MSP output link (the daemon opens and closes it), when configured
        self.msp: Link | None = None
        # appended to a file that has the header already (a restarted service)
        self.csv = (CsvWriter(record, block_rows=1, header=record.tell() == 0)
                    if record is not None else None)
        self.events_out = events_out
        #: the Zenoh publisher (``outputs.zenoh_pub.ZenohPublisher``) once started; the
        #: daemon publishes health and closes it
        self.zenoh: Any = None
        self.trace: Trace | None = None
        self.on_step: list[Callable[[StepResult, Received], None]] = []
        self.on_event: list[Callable[[Event, Received, float], None]] = []
        self._fault_since: dict[str, float] = {}

    def start_zenoh(self, cfg: ZenohSection, vehicle_id: str) -> None:
        """Start the Zenoh publisher of ``vehicle_id``, when enabled."""
        if not cfg.enabled:
            return
        try:
            from synthair_companion.outputs.zenoh_pub import ZenohPublisher
        except ImportError as exc:
            self.notice(logging.WARNING, f"zenoh enabled but unavailable: {exc}")
            return
        try:
            self.zenoh = ZenohPublisher(cfg, vehicle_id)
            self.zenoh.start()
        except Exception as exc:  # the MAVLink service runs on without zenoh
            self.notice(logging.WARNING, f"zenoh failed to start: {exc}")
            self.zenoh = None

    def event(self, ev: Event, res: StepResult | None, rx: Received) -> None:
        self.counters["events"] += 1
        # Durations and the rate limiter run on the autopilot's sample clock, like the
        # limiter's poll(); ev.t_s is the reception time (the process rows' time base).
        t_ev = float(ev.detail.get("t_sample_s", ev.t_s))
        since = self._fault_since.pop(ev.kind, None)
        if ev.state == "detected":
            self._fault_since[ev.kind] = t_ev
        sev, text = event_text(ev, res, None if since is None else t_ev - since)
        # a suspect's warnings have their own budget: they never delay the failure
        key = ev.kind if ev.stage == FAILED else f"{ev.kind}.{ev.stage}"
        for st in self.limiter.offer(key, t_ev, sev, text):
            self._send_statustext(st.severity, st.text)
        sent = time.monotonic()
        level = logging.CRITICAL if sev <= Severity.CRITICAL else (
            logging.WARNING if sev == Severity.WARNING else NOTICE)
        self.notice(level, f"event {ev.kind} {ev.state} ({ev.criterion}): {text}")
        if self.events_out is not None:
            self.events_out.write(ev.to_json() + "\n")
            self.events_out.flush()
        if self.zenoh is not None:
            try:
                from synthair_companion.outputs.payloads import event_payload

                self.zenoh.publish_event(event_payload(ev, self.zenoh.vehicle_id))
            except Exception:
                self.counters["hook_errors"] += 1
        for hook in self.on_event:
            try:
                hook(ev, rx, sent)
            except Exception:
                self.counters["hook_errors"] += 1

    def _send_statustext(self, severity: int, text: str) -> None:
        if self.session.autopilot is None:
            return
        if self.router.send_messages(self.encoder.statustext(severity, text)):
            self.counters["statustext_sent"] += 1

    def step(self, res: StepResult, rx: Received, t_in: int) -> None:
        """``t_in``: perf_counter_ns when the step's completing message reached the
        daemon (0 when not tracing)."""
        for st in self.limiter.poll(res.t_s):  # suppressed alerts whose turn came
            self._send_statustext(st.severity, st.text)
        due = self.scheduler.due(res.t_s)
        if due and self.session.autopilot is not None:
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

                self.zenoh.publish_airdata(airdata_from_result(res, self.zenoh.vehicle_id))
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
        # GNSS lost or excluded: the estimate coasts on the IMU, AIRSPEED flagged
        # UNHEALTHY until the GNSS is re-admitted (runner._gnss_clear: healthy for
        # gnss.recovery_s); SYN_ASPD still carries it for the script
        msgs = self.encoder.airdata(res.t_s, res.airspeed_mps, res.airspeed_sigma_mps,
                                    res.valid, resid, pitot_failed,
                                    degraded=bool(self.monitor.state.get("gnss_fault")))
        if not self.cfg.lua_fault_flag:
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

        ratio = self.cfg.msp_ratio or self.decoder.pitot_ratio
        # MSP carries the differential pressure of an equivalent airspeed (the autopilot
        # multiplies its EAS by EAS2TAS): our true airspeed / EAS2TAS.
        eas = max(res.airspeed_mps, 0.0) / self.decoder.eas2tas_at(res.t_s)
        dp = diff_pressure_for_airspeed(eas, ratio)
        ms = int(self.encoder.time_boot_ms(res.t_s))
        assert self.msp is not None
        if self.msp.send(encode_sensor_airspeed(dp, None, ms)):
            self.counters["msp_sent"] += 1
