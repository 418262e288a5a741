"""What the service says in words: the STATUSTEXT of each fault transition (at most
50 characters, MAVLink's STATUSTEXT.text) and the journal's line format.

Logs (journald-friendly): plain lines on stderr, each prefixed with a syslog level
``<N>`` (``<3>`` error, ``<4>`` warning, ``<5>`` notice, ``<6>`` info, ``<7>`` debug)
that journald turns into the PRIORITY field (``SyslogLevelPrefix=yes`` is systemd's
default); see :class:`JournalFormatter`.
"""

from __future__ import annotations

import logging
import math

from synthair_companion.core.pipeline import StepResult
from synthair_companion.mavlink.encode import Severity
from synthair_companion.mavlink.session import NOTICE
from synthair_companion.monitors.events import SUSPECT, Event

__all__ = ["NOTICE", "STATUSTEXT_MAX", "JournalFormatter", "event_text"]

#: Kinds of fault and how they are worded in STATUSTEXT.
_SENSOR_OF = {"pitot_fault": "PITOT", "gnss_fault": "GNSS", "accel_fault": "ACCEL",
              "rpm_fault": "RPM", "skew_fault": "SKEW"}
#: the model input an rpm or skew event names (``detail["input"]``)
_INPUT_NAME = {"pusher_rpm": "PUSHER RPM", "hover_rpm": "HOVER RPM", "skew": "SKEW"}
#: the accelerometer axis an accel event names (``detail["input"]``)
_AXIS_NAME = {"accel_x": "ACCEL X", "accel_y": "ACCEL Y", "accel_z": "ACCEL Z"}


class JournalFormatter(logging.Formatter):
    """``<N>name: message``: the syslog level prefix journald understands."""

    LEVELS = {logging.DEBUG: 7, logging.INFO: 6, 25: 5, logging.WARNING: 4,
              logging.ERROR: 3, logging.CRITICAL: 2}

    def format(self, record: logging.LogRecord) -> str:
        pri = self.LEVELS.get(record.levelno, 6)
        return f"<{pri}>{record.name}: {super().format(record)}"


#: The NOTICE level (between INFO and WARNING: recoveries) gets its name for journald.
logging.addLevelName(NOTICE, "NOTICE")


def _fmt(x: float | None, nd: int = 1) -> str:
    return "?" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


#: STATUSTEXT.text is char[50]: a longer text is split into chunks (MAVLink 2 id /
#: chunk_seq), which many ground stations show as two messages, so ours fit one.
STATUSTEXT_MAX = 50


def event_text(ev: Event, res: StepResult | None,
               fault_s: float | None = None) -> tuple[int, str]:
    """(severity, STATUSTEXT of at most 50 characters) for a fault transition: what
    happened (the criterion and its values) and what we do about it. Pitot failure
    CRITICAL (``PITOT FAIL high -9.8m/s 0.3s, synth 21.4``: the residual, how long it
    held, the synthetic airspeed used instead), a pitot suspect WARNING (``PITOT
    SUSPECT lift ...``, nothing changes), another sensor degraded WARNING, any
    recovery NOTICE. ``fault_s``: how long the fault lasted (for a recovery whose event
    does not say). The full detail is in the event (``--events``, Zenoh)."""
    d = ev.detail
    name = _SENSOR_OF.get(ev.kind, ev.kind.upper())
    syn = res.airspeed_mps if res is not None else d.get("synthetic_mps")
    if ev.state == "cleared":
        dur = d.get("fault_duration_s", fault_s)
        text = f"{name} OK again after {_fmt(dur)} s" if dur is not None else f"{name} OK again"
        if ev.kind == "pitot_fault":
            text += f", healthy {_fmt(d.get('healthy_for_s'))} s"
        else:
            text += f", {ev.criterion}, re-admitted"
        return int(Severity.NOTICE), text[:STATUSTEXT_MAX]
    if ev.kind == "pitot_fault":
        res_ = d.get("residual_mps")
        held = d.get("held_s", d.get("silent_s"))
        why = f"{res_:+.1f}m/s " if res_ is not None and math.isfinite(res_) else ""
        if ev.stage == SUSPECT:  # a warning: the autopilot keeps its pitot
            text = f"PITOT SUSPECT {ev.criterion} {why}{_fmt(held)}s, synth {_fmt(syn)}"
            return int(Severity.WARNING), text[:STATUSTEXT_MAX]
        text = f"PITOT FAIL {ev.criterion} {why}{_fmt(held)}s, synth {_fmt(syn)}"
        return int(Severity.CRITICAL), text[:STATUSTEXT_MAX]
    if d.get("input") in _INPUT_NAME:  # a model input names itself; the pitot is fine
        # (the input taken from its command fit, or its model rows excluded)
        how = "from command" if d.get("stand_in") else "model excluded"
        text = f"{_INPUT_NAME[d['input']]} FAULT {ev.criterion}, {how}"
        return int(Severity.WARNING), text[:STATUSTEXT_MAX]
    if ev.kind == "accel_fault" and d.get("input") in _AXIS_NAME:
        text = f"{_AXIS_NAME[d['input']]} FAULT {ev.criterion}, excluded"
        return int(Severity.WARNING), text[:STATUSTEXT_MAX]
    return int(Severity.WARNING), f"{name} FAULT {ev.criterion}: excluded, synth degraded"[
        :STATUSTEXT_MAX]
