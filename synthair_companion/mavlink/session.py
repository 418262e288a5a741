"""Our MAVLink session with the autopilot, sans-I/O (in the style of h11): which
HEARTBEAT is the autopilot, the stream requests with their COMMAND_ACK and the legacy
fallback, our own HEARTBEAT, heartbeat loss, reboots and the stream-rate check.

A :class:`Session` is a pure state machine. It is fed every received message with its
arrival time (:meth:`Session.receive`) and the time of each housekeeping tick
(:meth:`Session.tick`), and returns what to do as a list of actions: messages to send
(:class:`SendMessage`), what happened (:class:`AutopilotFound`, :class:`AutopilotLost`,
:class:`AutopilotBack`, :class:`AutopilotRebooted`, :class:`StreamsRequested`,
:class:`StreamsFallback`, :class:`StreamSlow`) and lines to log (:class:`Notice`,
:class:`LogLine`), in the order the caller must carry them out. It never reads the
clock, sleeps or touches a socket: every time is the caller's (seconds, one clock), so
a test drives it with plain numbers and messages. One state machine, one module (about
460 lines, a third of them the rules below with their sources).

Rules, each with its source:

- *The autopilot* is a component whose HEARTBEAT has ``autopilot`` other than
  MAV_AUTOPILOT_INVALID and ``type`` other than MAV_TYPE_GCS (heartbeat protocol,
  https://mavlink.io/en/services/heartbeat.html: "MAV_AUTOPILOT_INVALID for components
  that are not flight controllers"), of ``system_id`` when one is configured, and
  whose HEARTBEAT is *confirmed*: :data:`CONFIRM_FRAMES` frames of its system from
  the same source (link and peer address) within :data:`CONFIRM_WINDOW_S`. Each
  source's run is counted on its own (at most :data:`MAX_CANDIDATES` at once), so one
  spoofed HEARTBEAT, or a few frames claiming the real system from elsewhere, neither
  captures the session nor delays the real autopilot. The candidate's frames are held
  and handed on with the confirmation (:class:`Deliver`), so nothing the autopilot
  sent is lost to the wait. Once followed, only HEARTBEATs of that system *and*
  component from that source keep it alive; frames of its system from another source
  are dropped and counted (``counters["foreign_source"]``). A lost autopilot may come
  back from a new source (a restarted router's new port) through a new confirmation;
  another system never replaces it.
- The caller decodes exactly the frames of :class:`Deliver` actions: those of the
  followed system from its source, in order.
- A message type of the autopilot coming above :data:`FLOOD_FACTOR` times its
  requested rate (or :data:`FLOOD_MIN_HZ` when not requested) over one second of the
  autopilot's own clock (a timed message's reading, else the latest reading; before
  any, the arrival time) is a flood: while it lasts, no frame of that type is
  delivered (the filter coasts on the others and the monitors see stale inputs, rather
  than a hostile or broken stream), and each spell is counted and noticed once
  (``counters["flood_spells"]``). On the autopilot's clock, a log replayed ten times
  faster than it was flown is no flood; frames crowded between two of its readings
  are.
- It is *lost* when no HEARTBEAT of it came for ``heartbeat_timeout_s`` (the protocol
  leaves the number of missed heartbeats to the channel; 3 s is MAVSDK's
  ``_HEARTBEAT_TIMEOUT_S``, three missed 1 Hz heartbeats). A HEARTBEAT after a loss
  brings it back, and the streams are requested again (it may have restarted).
- It *rebooted* when its boot clock (``time_boot_ms``, or ``time_usec`` of the IMU
  messages) went back and stayed back, on evidence one frame cannot forge: a run of
  :data:`~synthair_companion.mavlink.timebase.REBOOT_FRAMES` frames on the new clock
  over half a second, with a HEARTBEAT or a SYSTEM_TIME among them
  (timebase.BootClock). The rates we set
  are gone with the reboot, so they are requested again. The rule and the messages the
  boot clock is read from are the decoder's (:mod:`synthair_companion.mavlink.timebase`),
  so the two agree on when a reboot happened.
- Streams are requested with MAV_CMD_SET_MESSAGE_INTERVAL, one COMMAND_LONG per
  message (https://mavlink.io/en/services/message_interval.html). Only a COMMAND_ACK
  addressed to us counts (``target_system``/``target_component``, 0 included:
  :meth:`Session._ack_is_ours`), as the autopilot acks another GCS's commands too. An
  ACK does not say which message it answers, so accepted ACKs are counted. A refusal,
  or no ACK for every request within ``ack_timeout_s``, falls back to the deprecated
  REQUEST_DATA_STREAM by ArduPilot stream group (:data:`DATA_STREAM_OF`), once per
  request.
- A requested stream that arrives below ``min_fraction`` of its rate over
  ``window_s``, ``settle_s`` after the request, is reported once (and its recovery
  once); not while the autopilot is silent (that is a heartbeat loss).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.mavlink.encode import (
    MAV_COMP_ID_ONBOARD_COMPUTER,
    MAV_STATE_STANDBY,
    OutputEncoder,
)
from synthair_companion.mavlink.timebase import BOOT_CLOCK_FIELDS, REBOOT, BootClock

# --- defaults, each with its source ------------------------------------------------

#: No autopilot HEARTBEAT for this long [s]: lost. MAVSDK ``_HEARTBEAT_TIMEOUT_S``
#: (three missed 1 Hz heartbeats; mavlink.io heartbeat protocol: "disconnected if a
#: number of expected messages are not received").
HEARTBEAT_TIMEOUT_S = 3.0
#: Our HEARTBEAT rate [Hz]: the heartbeat protocol's 1 Hz.
HEARTBEAT_HZ = 1.0
#: Wait this long [s] for the COMMAND_ACKs of SET_MESSAGE_INTERVAL before falling
#: back: MAVSDK's command sender gives a command 3 tries of 0.5 s (the command
#: protocol, https://mavlink.io/en/services/command.html, leaves the timeout open).
ACK_TIMEOUT_S = 1.5
#: The stream check (our choice, no standard): a stream below this fraction of the
#: requested rate ...
MIN_FRACTION = 0.5
#: ... over a window this long [s] ...
WINDOW_S = 5.0
#: ... judged from this long [s] after the request (time for the autopilot to apply it).
SETTLE_S = 3.0
#: Streams are not judged while the autopilot has been silent this long [s].
STREAM_CHECK_SILENCE_S = 0.5
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
_MAV_AUTOPILOT_INVALID = mavlink.MAV_AUTOPILOT_INVALID
_MAV_TYPE_GCS = mavlink.MAV_TYPE_GCS

#: ArduPilot's legacy MAV_DATA_STREAM group of each message (GCS_Common.cpp
#: STREAM_* tables), for REQUEST_DATA_STREAM.
DATA_STREAM_OF: dict[str, int] = {
    "RAW_IMU": 1, "SCALED_IMU2": 1, "SCALED_IMU3": 1, "SCALED_PRESSURE": 1,
    "SCALED_PRESSURE2": 1, "HIGHRES_IMU": 1,
    "GPS_RAW_INT": 2, "SYSTEM_TIME": 2,
    "SERVO_OUTPUT_RAW": 3,
    "GLOBAL_POSITION_INT": 6, "LOCAL_POSITION_NED": 6,
    "ATTITUDE": 10, "ATTITUDE_QUATERNION": 10,
    "VFR_HUD": 11,
    "WIND": 12, "RPM": 12, "AIRSPEED_AUTOCAL": 12, "ESC_TELEMETRY_1_TO_4": 12,
    "ESC_TELEMETRY_5_TO_8": 12, "EXTENDED_SYS_STATE": 12,
}

#: A HEARTBEAT is confirmed by this many frames of its system from its source (itself
#: included) ...: an autopilot streams tens of messages per second, and one spoofed
#: HEARTBEAT, or a replayed burst, does not (our choice; MAVSDK follows the first).
CONFIRM_FRAMES = 10
#: ... within this long [s] of that HEARTBEAT: the heartbeat timeout, within which a
#: live autopilot has sent its next HEARTBEAT and far more.
CONFIRM_WINDOW_S = HEARTBEAT_TIMEOUT_S
#: HEARTBEATs being confirmed at once, from one source and from all: a new one evicts
#: the least confirmed (fewest frames, then oldest) of its source, or of all when all
#: are full, so a flood of HEARTBEATs of many systems from one address cannot evict
#: another address's run (a router forwards a few systems from one address).
MAX_CANDIDATES_PER_SOURCE = 4
MAX_CANDIDATES = 16
#: Before the first autopilot is followed, the latest frames of component 1 of each
#: system and source are kept (of at most MAX_CANDIDATES sources) and delivered
#: before its HEARTBEAT when it is confirmed: the offline decoder trusts component 1
#: before the first HEARTBEAT (decode.py), and a daemon fed the same log must decode
#: the same frames. About 1 s of telemetry, the time to the next HEARTBEAT.
EARLY_FRAMES = 256

#: A message type coming above this many times its requested rate ... (a stream set
#: faster on the autopilot (SRn_) than we ask is a few times)
FLOOD_FACTOR = 10.0
#: ... or, when not requested, above this rate [Hz] (ArduPilot's fastest stream rate
#: is 50 Hz), over one second, is a flood.
FLOOD_MIN_HZ = 100.0

#: Log level of recoveries, between INFO and WARNING (journald NOTICE).
NOTICE = 25


@dataclass(frozen=True)
class SessionConfig:
    """What the session needs from the service configuration ([mavlink], [streams],
    [outputs] heartbeat_hz)."""

    #: follow only this system; None: the first autopilot heard
    system_id: int | None = None
    heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S
    #: our HEARTBEAT rate [Hz]; 0: none
    heartbeat_hz: float = HEARTBEAT_HZ
    #: ask for the streams at all
    request_streams: bool = True
    #: message name -> requested rate [Hz]
    rates_hz: Mapping[str, float] = field(default_factory=dict)
    ack_timeout_s: float = ACK_TIMEOUT_S
    min_fraction: float = MIN_FRACTION
    window_s: float = WINDOW_S
    settle_s: float = SETTLE_S


@dataclass
class AutopilotInfo:
    """The autopilot we follow, from its HEARTBEAT (times on the caller's clock)."""

    system_id: int
    component_id: int
    autopilot: int
    vehicle_type: int
    link: str
    first_seen: float  #: [s]
    last_heartbeat: float = 0.0  #: [s]
    last_rx: float = 0.0  #: its last message [s]
    lost: bool = False
    losses: int = 0
    reboots: int = 0
    #: the peer address it speaks from (link-specific: (host, port), a device path)
    peer: Any = None


@dataclass
class StreamState:
    """A requested stream: what we asked, what arrives."""

    name: str
    msg_id: int
    rate_hz: float
    arrivals: deque = field(default_factory=lambda: deque(maxlen=4096))
    slow: bool = False
    slow_reports: int = 0

    def rate(self, now: float, window_s: float) -> float:
        """Messages per second over the last ``window_s`` before ``now``."""
        while self.arrivals and now - self.arrivals[0] > window_s:
            self.arrivals.popleft()
        return len(self.arrivals) / window_s


# --- actions ----------------------------------------------------------------------


@dataclass(frozen=True)
class SendMessage:
    """Send ``msg`` on every link. ``kind``: what it is (``"heartbeat"``,
    ``"set_message_interval"``, ``"request_data_stream"``), for the caller's counters."""

    msg: Any
    kind: str


@dataclass(frozen=True)
class Deliver:
    """Decode these frames, in order: the autopilot's (held until its confirmation,
    then each as it arrives), each with its arrival time [s]."""

    frames: tuple[tuple[Any, float], ...]


@dataclass(frozen=True)
class Notice:
    """A service notice: log it at ``level`` (a :mod:`logging` level) and keep it."""

    level: int
    text: str


@dataclass(frozen=True)
class LogLine:
    """An informational line to log (not a notice)."""

    text: str


@dataclass(frozen=True)
class AutopilotFound:
    """The autopilot was identified: our messages now speak as its system id."""

    autopilot: AutopilotInfo


@dataclass(frozen=True)
class AutopilotLost:
    """No HEARTBEAT of the autopilot for ``silent_s``."""

    autopilot: AutopilotInfo
    silent_s: float


@dataclass(frozen=True)
class AutopilotBack:
    """A HEARTBEAT of the lost autopilot came again."""

    autopilot: AutopilotInfo


@dataclass(frozen=True)
class AutopilotRebooted:
    """The autopilot's boot clock went back."""

    autopilot: AutopilotInfo


@dataclass(frozen=True)
class StreamsRequested:
    """SET_MESSAGE_INTERVAL was sent for every configured stream."""

    system_id: int
    rates_hz: Mapping[str, float]


@dataclass(frozen=True)
class StreamsFallback:
    """REQUEST_DATA_STREAM was sent (``groups``: stream group -> rate [Hz])."""

    reason: str
    groups: Mapping[int, int]


@dataclass(frozen=True)
class StreamSlow:
    """A stream fell below ``min_fraction`` of its requested rate."""

    name: str
    rate_hz: float
    requested_hz: float


Action = (SendMessage | Deliver | Notice | LogLine | AutopilotFound | AutopilotLost
          | AutopilotBack | AutopilotRebooted | StreamsRequested | StreamsFallback
          | StreamSlow)


@dataclass
class _Candidate:
    """A HEARTBEAT being confirmed: its source, when it came, the frames held (with
    their arrival times)."""

    heartbeat: Any
    link: str
    peer: Any
    since: float
    held: list = field(default_factory=list)


class Session:
    """The session with one autopilot (see the module doc for the rules)."""

    def __init__(self, config: SessionConfig | None = None) -> None:
        self.config = config if config is not None else SessionConfig()
        self.autopilot: AutopilotInfo | None = None
        #: the streams of the last request, by message name
        self.streams: dict[str, StreamState] = {}
        self._enc = OutputEncoder()
        self._request_time: float | None = None
        self._ack_pending: set[int] = set()
        self._acked: set[int] = set()
        self._fallback_sent = False
        self._next_heartbeat = 0.0
        self._clock = BootClock()
        #: (link, peer, system, component) -> the HEARTBEAT being confirmed
        self._candidates: dict[tuple, _Candidate] = {}
        #: (link, peer, system) -> its component 1's latest frames before any HEARTBEAT
        #: was followed (the offline decoder reads those too: :data:`EARLY_FRAMES`)
        self._early: dict[tuple, deque] = {}
        #: frames not delivered: ``other_system`` (not the followed system's, once one
        #: is followed), ``foreign_source`` (the followed system's from another
        #: source), ``unconfirmed`` (held for a HEARTBEAT never confirmed), ``flooded``
        #: (of a type in a flood spell); and ``flood_spells``
        self.counters = {"other_system": 0, "foreign_source": 0, "unconfirmed": 0,
                         "flooded": 0, "flood_spells": 0}
        #: message type -> its latest times on the autopilot's clock (as many as its
        #: flood rate) and whether it is in a flood spell
        self._gates: dict[str, tuple[deque, list[bool]]] = {}

    # ------------------------------------------------------------------ input
    def receive(self, msg: Any, now: float, link: str = "", peer: Any = None) -> list[Action]:
        """One received message (a pymavlink message), arrived at ``now`` on the link
        named ``link`` from ``peer``; returns the actions it calls for (often none),
        :class:`Deliver` among them for the frames to decode."""
        out: list[Action] = []
        mtype = msg.get_type()
        hdr = msg.get_header()
        ap = self.autopilot
        if ap is not None and hdr.srcSystem != ap.system_id:
            self.counters["other_system"] += 1
            if not ap.lost:
                return out
        if ap is None or link != ap.link or peer != ap.peer:
            if ap is None or ap.lost:
                self._identify(msg, mtype, hdr, now, link, peer, out)
            elif hdr.srcSystem == ap.system_id:
                self.counters["foreign_source"] += 1
            return out
        if hdr.srcSystem != ap.system_id:
            return out
        if self._flooded(msg, mtype, now, out):
            return out
        if hdr.srcComponent == ap.component_id:
            ap.last_rx = now
            if mtype == "HEARTBEAT":
                self._heartbeat(now, out)
            elif mtype == "COMMAND_ACK":
                self._command_ack(msg, out)
            self._timed(msg, mtype, now, out)
        out.append(Deliver(((msg, now),)))
        return out

    def _flooded(self, msg: Any, mtype: str, now: float, out: list[Action]) -> bool:
        """Whether a frame of ``mtype`` arriving at ``now`` is part of a flood spell
        (more than the type's flood rate within one second of the autopilot's clock)."""
        clock = BOOT_CLOCK_FIELDS.get(mtype)
        if clock is not None:
            t = getattr(msg, clock[0]) * clock[1]
        else:
            t = self._clock.last_s if self._clock.last_s is not None else now
        gate = self._gates.get(mtype)
        if gate is None:
            hz = self.config.rates_hz.get(mtype)
            limit = FLOOD_MIN_HZ if hz is None else max(FLOOD_FACTOR * hz, FLOOD_MIN_HZ)
            gate = self._gates[mtype] = (deque(maxlen=int(limit) + 1), [False])
        times, spell = gate
        times.append(t)
        flood = len(times) == times.maxlen and abs(t - times[0]) < 1.0
        if flood != spell[0]:
            spell[0] = flood
            if flood:
                self.counters["flood_spells"] += 1
                out.append(Notice(logging.WARNING, f"{mtype} flood: over {times.maxlen - 1} "
                                  "per second from the autopilot's address; not used while "
                                  "it lasts"))
            else:
                out.append(Notice(NOTICE, f"{mtype} flood over"))
        if flood:
            self.counters["flooded"] += 1
        return flood

    def _timed(self, msg: Any, mtype: str, now: float, out: list[Action]) -> None:
        """A message of the autopilot's component: the stream count and its clock."""
        st = self.streams.get(mtype)
        if st is not None:
            st.arrivals.append(now)
        clock = BOOT_CLOCK_FIELDS.get(mtype)
        if clock is not None:
            self._boot_clock(getattr(msg, clock[0]) * clock[1], now, mtype == "SYSTEM_TIME",
                             out)

    def tick(self, now: float, system_status: int = MAV_STATE_STANDBY) -> list[Action]:
        """Time passed to ``now``: our HEARTBEAT when due (``system_status``: its
        MAV_STATE), heartbeat loss, the ACK timeout and the stream check."""
        out: list[Action] = []
        cfg = self.config
        ap = self.autopilot
        if ap is None:
            return out
        if cfg.heartbeat_hz > 0 and now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0 / cfg.heartbeat_hz
            out.append(SendMessage(self._enc.heartbeat(system_status), "heartbeat"))
        if not ap.lost and now - ap.last_heartbeat > cfg.heartbeat_timeout_s:
            ap.lost = True
            ap.losses += 1
            silent = now - ap.last_heartbeat
            out.append(Notice(logging.WARNING, f"autopilot {ap.system_id} heartbeat lost "
                              f"({silent:.1f} s silent)"))
            out.append(AutopilotLost(ap, silent))
        if not ap.lost and now - ap.last_rx <= STREAM_CHECK_SILENCE_S:
            # a source that just went silent is a heartbeat loss, not slow streams
            self._check_streams(now, out)
        return out

    def stream_rates(self, now: float) -> dict[str, dict[str, Any]]:
        """Each requested stream: requested and received rate [Hz], and whether it is
        reported slow (the health report's ``streams``)."""
        w = self.config.window_s
        return {n: {"requested_hz": st.rate_hz, "rate_hz": st.rate(now, w), "slow": st.slow}
                for n, st in self.streams.items()}

    # ------------------------------------------------------------------ rules
    def _identify(self, m: Any, mtype: str, hdr: Any, now: float, link: str, peer: Any,
                  out: list[Action]) -> None:
        """A frame from elsewhere than the followed source, with no autopilot followed
        or the followed one lost: candidates from autopilot HEARTBEATs, confirmed by a
        run of frames from their source."""
        cands = self._candidates
        if self.autopilot is None and hdr.srcComponent == 1 and mtype != "HEARTBEAT":
            src = (link, peer, hdr.srcSystem)
            early = self._early.get(src)
            if early is None:
                if len(self._early) >= MAX_CANDIDATES:
                    self._early.pop(next(iter(self._early)))
                early = self._early[src] = deque(maxlen=EARLY_FRAMES)
            if not any(k[:3] == src for k in cands):
                early.append((m, now))
        for key in [k for k, c in cands.items() if now - c.since > CONFIRM_WINDOW_S]:
            self.counters["unconfirmed"] += len(cands.pop(key).held)
        want = self.config.system_id
        ap = self.autopilot  # lost: only it may come back (from a new source)
        if (mtype == "HEARTBEAT" and m.autopilot != _MAV_AUTOPILOT_INVALID
                and m.type != _MAV_TYPE_GCS and (want is None or hdr.srcSystem == want)
                and (ap is None or (hdr.srcSystem, hdr.srcComponent)
                     == (ap.system_id, ap.component_id))):
            key = (link, peer, hdr.srcSystem, hdr.srcComponent)
            if key not in cands:
                mine = [k for k in cands if k[:2] == key[:2]]
                for full, among in ((MAX_CANDIDATES_PER_SOURCE, mine),
                                    (MAX_CANDIDATES, list(cands))):
                    if len(among) >= full:  # evict the least confirmed, oldest
                        least = min(among, key=lambda k: (len(cands[k].held), cands[k].since))
                        self.counters["unconfirmed"] += len(cands.pop(least).held)
                        break
                cands[key] = _Candidate(m, link, peer, now)
        for key, c in cands.items():
            if key[0] == link and key[1] == peer and key[2] == hdr.srcSystem:
                c.held.append((m, now))
                if len(c.held) >= CONFIRM_FRAMES:
                    self._follow(c, key, now, out)
                    return

    def _follow(self, c: _Candidate, key: tuple, now: float, out: list[Action]) -> None:
        """A confirmed candidate: follow it (or the lost autopilot, back from a new
        source), and deliver what it held."""
        for k, other in self._candidates.items():
            if k != key:
                self.counters["unconfirmed"] += len(other.held)
        self._candidates = {}
        hb, ap = c.heartbeat, self.autopilot
        sysid, compid = key[2], key[3]
        if ap is not None and (ap.system_id, ap.component_id) == (sysid, compid):
            ap.link, ap.peer = c.link, c.peer  # back from a new source
            out.append(Notice(NOTICE, f"autopilot {sysid} speaks from {c.peer} on {c.link}"))
        else:
            self.autopilot = ap = AutopilotInfo(sysid, compid, hb.autopilot, hb.type, c.link,
                                                now, now, peer=c.peer)
            self._clock = BootClock()
            out.append(Notice(NOTICE, f"autopilot found: system {ap.system_id} component "
                              f"{ap.component_id} autopilot {ap.autopilot} type "
                              f"{ap.vehicle_type} on {c.link}"))
            out.append(AutopilotFound(ap))
            self._request_streams(now, out)
        for m, t in c.held:  # its frames count as they would have, in order
            if m.get_header().srcComponent != compid:
                continue
            mtype = m.get_type()
            if mtype == "HEARTBEAT":
                self._heartbeat(t, out)
            self._timed(m, mtype, t, out)
        ap.last_rx = now
        early = self._early.pop(key[:3], ())
        self._early = {}
        out.append(Deliver((*early, *c.held)))

    def _heartbeat(self, now: float, out: list[Action]) -> None:
        """A HEARTBEAT of the followed component."""
        ap = self.autopilot
        assert ap is not None
        self._clock.heartbeat()
        ap.last_heartbeat = now
        if ap.lost:
            ap.lost = False
            out.append(Notice(NOTICE, f"autopilot {ap.system_id} heartbeat back: requesting "
                              "the streams again"))
            out.append(AutopilotBack(ap))
            self._request_streams(now, out)

    def _boot_clock(self, boot_s: float, now: float, system_time: bool,
                    out: list[Action]) -> None:
        if self._clock.read(boot_s, now, system_time) != REBOOT:
            return
        ap = self.autopilot
        assert ap is not None
        ap.reboots += 1
        out.append(Notice(logging.WARNING, "autopilot reboot (its clock went back and "
                          "stayed back): requesting the streams again"))
        out.append(AutopilotRebooted(ap))
        self._request_streams(now, out)

    def _request_streams(self, now: float, out: list[Action]) -> None:
        """SET_MESSAGE_INTERVAL for each configured stream; REQUEST_DATA_STREAM follows
        from :meth:`tick` if no COMMAND_ACK accepts them in time."""
        cfg = self.config
        ap = self.autopilot
        if not cfg.request_streams or ap is None:
            return
        self.streams = {}
        self._ack_pending = set()
        self._acked = set()
        self._fallback_sent = False
        for name, hz in cfg.rates_hz.items():
            mid = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            self.streams[name] = StreamState(name, mid, hz)
            out.append(SendMessage(self._enc.set_message_interval(
                ap.system_id, ap.component_id, mid, hz), "set_message_interval"))
            self._ack_pending.add(mid)
        self._request_time = now
        out.append(StreamsRequested(ap.system_id, dict(cfg.rates_hz)))
        out.append(LogLine(f"requested streams from system {ap.system_id}: " + ", ".join(
            f"{n} {r:g} Hz" for n, r in cfg.rates_hz.items())))

    def _ack_is_ours(self, m: Any) -> bool:
        """Whether a COMMAND_ACK answers our command. common.xml COMMAND_ACK:
        ``target_system`` "System ID of the target recipient. This is the ID of the
        system that sent the command for which this COMMAND_ACK is an acknowledgement",
        ``target_component`` likewise for the component. We send as the autopilot's
        system id and MAV_COMP_ID_ONBOARD_COMPUTER (encode.py). 0 is taken as ours: the
        two are MAVLink 2 extension fields, 0 when the sender's dialect predates them."""
        ap = self.autopilot
        assert ap is not None
        return (m.target_system in (0, ap.system_id)
                and m.target_component in (0, MAV_COMP_ID_ONBOARD_COMPUTER))

    def _command_ack(self, m: Any, out: list[Action]) -> None:
        if m.command != MAV_CMD_SET_MESSAGE_INTERVAL or not self._ack_is_ours(m):
            return
        if m.result == MAV_RESULT_ACCEPTED and self._ack_pending:
            self._acked.add(self._ack_pending.pop())
        elif m.result != MAV_RESULT_ACCEPTED and not self._fallback_sent:
            self._fallback(f"SET_MESSAGE_INTERVAL refused (result {m.result})", out)

    def _fallback(self, why: str, out: list[Action]) -> None:
        ap = self.autopilot
        if ap is None:
            return
        self._fallback_sent = True
        groups: dict[int, float] = {}
        for name, hz in self.config.rates_hz.items():
            g = DATA_STREAM_OF.get(name)
            if g is not None:
                groups[g] = max(groups.get(g, 0.0), hz)
        rates = {g: max(1, int(round(hz))) for g, hz in groups.items()}
        out.append(StreamsFallback(why, rates))
        for g, hz in rates.items():
            out.append(SendMessage(self._enc.request_data_stream(
                ap.system_id, ap.component_id, g, hz), "request_data_stream"))
        out.append(LogLine(f"{why}: REQUEST_DATA_STREAM for groups " + ", ".join(
            f"{g} at {int(round(h))} Hz" for g, h in groups.items())))

    def _check_streams(self, now: float, out: list[Action]) -> None:
        cfg = self.config
        if self._request_time is None:
            return
        since = now - self._request_time
        if not self._fallback_sent and self._ack_pending and since >= cfg.ack_timeout_s:
            self._fallback(f"no COMMAND_ACK within {cfg.ack_timeout_s:g} s", out)
        if since < cfg.settle_s + cfg.window_s:
            return
        for st in self.streams.values():
            got = st.rate(now, cfg.window_s)
            slow = got < cfg.min_fraction * st.rate_hz
            if slow and not st.slow:
                st.slow_reports += 1
                out.append(StreamSlow(st.name, got, st.rate_hz))
                out.append(Notice(logging.WARNING, f"stream {st.name} too slow: {got:.1f} Hz "
                                  f"received, {st.rate_hz:g} Hz requested"))
            elif st.slow and not slow:
                out.append(Notice(NOTICE, f"stream {st.name} at {got:.1f} Hz again"))
            st.slow = slow


__all__ = [
    "ACK_TIMEOUT_S",
    "CONFIRM_FRAMES",
    "CONFIRM_WINDOW_S",
    "DATA_STREAM_OF",
    "FLOOD_FACTOR",
    "FLOOD_MIN_HZ",
    "HEARTBEAT_HZ",
    "HEARTBEAT_TIMEOUT_S",
    "MAX_CANDIDATES",
    "MAX_CANDIDATES_PER_SOURCE",
    "MIN_FRACTION",
    "NOTICE",
    "SETTLE_S",
    "WINDOW_S",
    "Action",
    "AutopilotBack",
    "AutopilotFound",
    "AutopilotInfo",
    "AutopilotLost",
    "AutopilotRebooted",
    "Deliver",
    "LogLine",
    "Notice",
    "SendMessage",
    "Session",
    "SessionConfig",
    "StreamSlow",
    "StreamState",
    "StreamsFallback",
    "StreamsRequested",
]
