"""What the service reports about itself: its counters, the health report
(``Daemon.health``, the Zenoh ``health`` payload's shape), the compact line logged
every ``health.log_interval_s``, the arrival bookkeeping of each input they read, and
whether the service deserves its systemd watchdog ping (:func:`is_advancing`).

An input's rate is its arrivals over the last ``streams.window_s``; it is stale when
nothing came for ``health.stale_s`` (or never).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from synthair_companion.core import samples as S
from synthair_companion.mavlink.session import (
    AutopilotLost,
    AutopilotRebooted,
    StreamsFallback,
    StreamSlow,
    StreamsRequested,
)

if TYPE_CHECKING:  # pragma: no cover
    from synthair_companion.service.daemon import Daemon

#: What the daemon counts (``Daemon.counters``, the health report's ``counters``).
COUNTERS = (
    "messages", "steps", "events", "handler_errors", "hook_errors", "statustext_sent",
    "airspeed_sent", "wind_sent", "heartbeat_sent", "msp_sent", "stream_requests",
    "stream_fallbacks", "reboots", "heartbeat_losses", "slow_stream_reports",
)
#: Session events the daemon counts, and the counter of each.
COUNTER_OF: dict[type, str] = {
    AutopilotLost: "heartbeat_losses",
    AutopilotRebooted: "reboots",
    StreamsRequested: "stream_requests",
    StreamsFallback: "stream_fallbacks",
    StreamSlow: "slow_stream_reports",
}

#: Sample class -> input name in the health report.
INPUT_OF: dict[type, str] = {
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


@dataclass
class InputState:
    last_rx: float | None = None
    arrivals: deque = field(default_factory=lambda: deque(maxlen=8192))


def note_arrival(inputs: dict[str, InputState], sample: S.Sample, rx_s: float) -> None:
    """Count ``sample``, received at ``rx_s`` [s], for its input."""
    name = INPUT_OF.get(type(sample))
    if name is not None:
        inp = inputs.get(name)
        if inp is None:
            inp = inputs[name] = InputState()
        inp.last_rx = rx_s
        inp.arrivals.append(rx_s)


def health_report(d: Daemon, now: float) -> dict[str, Any]:
    """The health of daemon ``d`` at ``now`` [s, its clock], as a JSON-ready dict."""
    window = d.cfg.streams.window_s
    inputs = {}
    for name, st in d.inputs.items():
        while st.arrivals and now - st.arrivals[0] > window:
            st.arrivals.popleft()
        age = None if st.last_rx is None else now - st.last_rx
        inputs[name] = {"age_s": age, "rate_hz": len(st.arrivals) / window,
                        "stale": age is None or age > d.cfg.health.stale_s}
    links = {}
    bad = 0
    for lk in d.router.links.values():
        h = lk.health()
        bad += int(h.get("bad_frames", 0) or 0)
        links[lk.name] = {"state": h["state"], "counters": {
            k: v for k, v in h.items() if isinstance(v, int | float) and not isinstance(
                v, bool)}}
    res = d.last_result
    ap = d.autopilot
    stats = d.decoder.stats
    files = {name: fh.health() for name, fh in (("record", d.record), ("events", d.events_out))
             if hasattr(fh, "health")}
    return {
        "t_s": now,
        "vehicle_id": d.vehicle_id,
        "uptime_s": now - d.started_wall,
        "ready": d.ready,
        "autopilot": None if ap is None else {
            "system_id": ap.system_id, "component_id": ap.component_id,
            "autopilot": ap.autopilot, "type": ap.vehicle_type,
            "heartbeat_age_s": now - ap.last_heartbeat, "lost": ap.lost,
            "losses": ap.losses, "reboots": ap.reboots,
            "link": ap.link, "peer": None if ap.peer is None else str(ap.peer)},
        "inputs": inputs,
        "streams": d.session.stream_rates(now),
        "links": links,
        "counters": {**d.counters, "bad_frames": bad,
                     "rejected_samples": sum(stats.rejected.values()),
                     "foreign_system": stats.foreign_system,
                     # refused by the signing policy (mavlink/framing.py)
                     "bad_signature": sum(lk.stats.bad_signature
                                          for lk in d.router.links.values()),
                     "unsigned_rejected": sum(lk.stats.unsigned_rejected
                                              for lk in d.router.links.values()),
                     # datagrams the kernel dropped, its receive buffer full (udp.py)
                     "kernel_drops": sum(v["counters"].get("kernel_drops", 0) or 0
                                         for v in links.values()),
                     # the session's (mavlink/session.py): frames not delivered (of
                     # other systems, of the autopilot's from another source, held for
                     # a HEARTBEAT never confirmed, in a flood) and the flood spells
                     **{f"session_{k}": v for k, v in d.session.counters.items()},
                     "statustext_suppressed": d.fanout.limiter.suppressed},
        "rejected": dict(stats.rejected),
        # --record and --events: a write error (a full disk), what waits to be retried
        "files": files,
        "estimator": {
            "running": bool(d.monitor.pipeline.running),
            "converged": bool(res is not None and res.valid and not res.converging),
            "steps": d.counters["steps"],
            "airspeed_mps": None if res is None else res.airspeed_mps,
            "airspeed_sigma_mps": None if res is None else res.airspeed_sigma_mps,
            "faults": dict(d.monitor.state),
            # GNSS innovation alarms put down to the force model (Table 4 isolation)
            "gnss_alarms_withheld": d.monitor.gnss_alarms_withheld},
    }


def compact_health(h: dict[str, Any]) -> dict[str, Any]:
    """The compact form of health report ``h`` (the line logged)."""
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
                                      "handler_errors", "statustext_sent",
                                      "kernel_drops")},
    }


def counters_summary(counters: dict[str, int]) -> str:
    """The counters in one line (logged at shutdown)."""
    c = counters
    return (f"{c['messages']} messages, {c['steps']} steps, {c['events']} events, "
            f"{c['statustext_sent']} STATUSTEXT, {c['airspeed_sent']} AIRSPEED, "
            f"{c['handler_errors']} handler errors")


def is_advancing(d: Daemon, now: float) -> bool:
    """Whether daemon ``d`` deserves a WATCHDOG=1 ping at ``now`` (the housekeeping
    task that asks is itself proof the event loop runs). False only when the pipeline
    is stuck: it has been stepping, samples keep arriving (within ``health.stale_s``),
    but no step came for ``health.stall_s``. A link that is idle but alive (no
    autopilot, or an autopilot on the ground with no filter steps yet) is not a fault
    of ours: restarting us would not help, so the ping continues."""
    hc = d.cfg.health
    if d.last_step_wall is None or d.last_sample_wall is None:
        return True
    samples_arriving = now - d.last_sample_wall <= hc.stale_s
    return not (samples_arriving and d.monitor.pipeline.running
                and now - d.last_step_wall > hc.stall_s)
