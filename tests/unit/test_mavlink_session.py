"""The MAVLink session (mavlink/session.py) driven with plain messages and times, no
sockets and no clock: identification (spoofed HEARTBEATs from another system or
component do not capture it), stream requests with COMMAND_ACK accepted, refused or
missing (the REQUEST_DATA_STREAM fallback), our HEARTBEAT, heartbeat loss and return,
reboots (the boot clock going back) and the stream-rate check."""

from __future__ import annotations

import ast
import logging
from pathlib import Path

import pytest

from synthair_companion.mavlink import session as session_mod
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.mavlink.encode import MAV_STATE_ACTIVE, MAV_STATE_STANDBY
from synthair_companion.mavlink.session import (
    NOTICE,
    AutopilotBack,
    AutopilotFound,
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

RATES = {"RAW_IMU": 25.0, "ATTITUDE": 25.0, "GLOBAL_POSITION_INT": 10.0}
CFG = SessionConfig(rates_hz=RATES, heartbeat_timeout_s=3.0, ack_timeout_s=1.5,
                    settle_s=1.0, window_s=2.0, min_fraction=0.5)
T0 = 1000.0
FIXED_WING, ARDUPILOT = 1, 3


def frame(sysid: int, compid: int, msg):
    """``msg`` as received from (sysid, compid): packed and decoded again."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return mav.decode(bytearray(msg.pack(mav)))


def heartbeat(sysid: int = 1, compid: int = 1, *, mav_type: int = FIXED_WING,
              autopilot: int = ARDUPILOT):
    return frame(sysid, compid, mavlink.MAVLink_heartbeat_message(mav_type, autopilot, 0, 0,
                                                                    4, 3))


def ack(result: int, command: int = 511, sysid: int = 1, compid: int = 1,
        target: tuple[int, int] = (0, 0)):
    """A COMMAND_ACK from (sysid, compid) to ``target`` (system, component); (0, 0):
    the extension fields left out, as by a sender whose dialect predates them."""
    return frame(sysid, compid, mavlink.MAVLink_command_ack_message(command, result, 0, 0,
                                                                     *target))


def attitude(boot_ms: int, sysid: int = 1, compid: int = 1):
    return frame(sysid, compid, mavlink.MAVLink_attitude_message(boot_ms, 0, 0, 0, 0, 0, 0))


def raw_imu(boot_us: int):
    return frame(1, 1, mavlink.MAVLink_raw_imu_message(boot_us, 0, 0, 1000, 0, 0, 0, 0, 0, 0))


def sent(actions, kind: str | None = None) -> list:
    return [a.msg for a in actions if isinstance(a, SendMessage)
            and (kind is None or a.kind == kind)]


def of(actions, cls) -> list:
    return [a for a in actions if isinstance(a, cls)]


def found(cfg: SessionConfig = CFG, t: float = T0) -> Session:
    s = Session(cfg)
    assert of(s.receive(heartbeat(), t, "link0"), AutopilotFound)
    return s


# --------------------------------------------------------------------- identification
def test_the_first_autopilot_heartbeat_is_followed_and_its_streams_requested():
    s = Session(CFG)
    assert s.receive(heartbeat(mav_type=mavlink.MAV_TYPE_GCS), T0) == []
    assert s.receive(heartbeat(autopilot=mavlink.MAV_AUTOPILOT_INVALID), T0) == []
    assert s.receive(attitude(5000), T0) == [] and s.autopilot is None
    out = s.receive(heartbeat(), T0 + 0.1, "link0:udpin")
    # notice, the event, then the requests in the configured order
    assert isinstance(out[0], Notice) and out[0].level == NOTICE
    assert out[0].text == ("autopilot found: system 1 component 1 autopilot 3 type 1 "
                           "on link0:udpin")
    assert isinstance(out[1], AutopilotFound) and out[1].autopilot is s.autopilot
    cmds = sent(out, "set_message_interval")
    assert [(m.target_system, m.target_component, m.command) for m in cmds] == [(1, 1, 511)] * 3
    assert [(int(m.param1), m.param2) for m in cmds] == [(27, 40000.0), (30, 40000.0),
                                                         (33, 100000.0)]
    assert of(out, StreamsRequested) == [StreamsRequested(1, RATES)]
    assert of(out, LogLine)[0].text == ("requested streams from system 1: RAW_IMU 25 Hz, "
                                        "ATTITUDE 25 Hz, GLOBAL_POSITION_INT 10 Hz")
    ap = s.autopilot
    assert (ap.system_id, ap.component_id, ap.autopilot, ap.vehicle_type, ap.link) == (
        1, 1, ARDUPILOT, FIXED_WING, "link0:udpin")


def test_a_configured_system_id_ignores_other_systems():
    s = Session(SessionConfig(system_id=2, rates_hz=RATES))
    assert s.receive(heartbeat(sysid=1), T0) == [] and s.autopilot is None
    assert of(s.receive(heartbeat(sysid=2), T0), AutopilotFound)
    assert s.autopilot.system_id == 2


def test_spoofed_heartbeats_of_another_system_or_component_do_not_capture_it():
    s = found()
    for spoof in (heartbeat(sysid=7), heartbeat(sysid=1, compid=42)):
        assert s.receive(spoof, T0 + 2.0) == []
    assert (s.autopilot.system_id, s.autopilot.component_id) == (1, 1)
    assert s.autopilot.last_heartbeat == T0  # the spoofs did not keep it alive
    s.receive(attitude(1000), T0 + 3.05)  # ... its telemetry does not either
    out = s.tick(T0 + 3.1)
    assert [a.silent_s for a in of(out, AutopilotLost)] == [pytest.approx(3.1)]
    # lost: a spoof does not bring it back (no re-request), its own HEARTBEAT does
    assert s.receive(heartbeat(sysid=1, compid=42), T0 + 4.0) == []
    assert s.receive(heartbeat(sysid=7), T0 + 4.0) == []
    assert s.autopilot.lost
    back = s.receive(heartbeat(), T0 + 5.0)
    assert of(back, AutopilotBack) and not s.autopilot.lost


def test_messages_of_other_components_neither_ack_nor_count_as_streams():
    s = found()
    s.receive(ack(0, compid=42), T0 + 0.1)
    s.receive(ack(0, sysid=7), T0 + 0.1)
    s.receive(attitude(1000, compid=42), T0 + 0.2)
    assert len(s.streams["ATTITUDE"].arrivals) == 0
    s.receive(attitude(1100), T0 + 1.4)
    assert of(s.tick(T0 + 1.5), StreamsFallback)  # still no ACK of the autopilot's


# --------------------------------------------------------------------- COMMAND_ACK
def test_accepted_acks_for_every_request_mean_no_fallback():
    s = found()
    for _ in RATES:
        assert s.receive(ack(mavlink.MAV_RESULT_ACCEPTED), T0 + 0.2) == []
    s.receive(attitude(2000), T0 + 1.9)
    assert not of(s.tick(T0 + 2.0), StreamsFallback)


def test_a_refused_request_falls_back_to_request_data_stream_once():
    s = found()
    out = s.receive(ack(mavlink.MAV_RESULT_DENIED), T0 + 0.2)
    [fb] = of(out, StreamsFallback)
    assert fb.reason == "SET_MESSAGE_INTERVAL refused (result 2)"
    assert fb.groups == {1: 25, 10: 25, 6: 10}  # RAW_IMU, ATTITUDE, GLOBAL_POSITION_INT
    reqs = sent(out, "request_data_stream")
    assert [(m.target_system, m.target_component, m.req_stream_id, m.req_message_rate,
             m.start_stop) for m in reqs] == [(1, 1, 1, 25, 1), (1, 1, 10, 25, 1),
                                              (1, 1, 6, 10, 1)]
    assert of(out, LogLine)[0].text == ("SET_MESSAGE_INTERVAL refused (result 2): "
                                        "REQUEST_DATA_STREAM for groups 1 at 25 Hz, "
                                        "10 at 25 Hz, 6 at 10 Hz")
    assert s.receive(ack(mavlink.MAV_RESULT_DENIED), T0 + 0.3) == []
    s.receive(attitude(2000), T0 + 1.9)
    assert not of(s.tick(T0 + 2.0), StreamsFallback)  # and no second one on timeout


def test_no_ack_in_time_falls_back_and_other_commands_acks_do_not_count():
    s = found()
    s.receive(ack(mavlink.MAV_RESULT_ACCEPTED, command=400), T0 + 0.1)  # an ARM ack
    s.receive(ack(mavlink.MAV_RESULT_ACCEPTED), T0 + 0.1)  # one of three
    s.receive(attitude(1000), T0 + 1.3)
    assert not of(s.tick(T0 + 1.4), StreamsFallback)
    out = s.tick(T0 + 1.5)
    [fb] = of(out, StreamsFallback)
    assert fb.reason == "no COMMAND_ACK within 1.5 s"
    assert len(sent(out, "request_data_stream")) == 3
    assert not of(s.tick(T0 + 1.6), StreamsFallback)


def test_only_acks_addressed_to_us_count():
    # we speak as the autopilot's system (1) and component 191: another GCS's ACKs
    # (system 255, or our system with another component) neither accept nor refuse
    s = found()
    for target in ((255, 190), (1, 190), (255, 191)):
        assert s.receive(ack(mavlink.MAV_RESULT_ACCEPTED, target=target), T0 + 0.1) == []
        assert s.receive(ack(mavlink.MAV_RESULT_DENIED, target=target), T0 + 0.1) == []
    s.receive(attitude(1000), T0 + 1.4)
    assert of(s.tick(T0 + 1.5), StreamsFallback)  # no ACK of ours: the timeout's
    s = found()
    for target in ((1, 191), (0, 191), (1, 0)):
        assert s.receive(ack(mavlink.MAV_RESULT_ACCEPTED, target=target), T0 + 0.2) == []
    s.receive(attitude(2000), T0 + 1.9)
    assert not of(s.tick(T0 + 2.0), StreamsFallback)
    s = found()
    assert of(s.receive(ack(mavlink.MAV_RESULT_DENIED, target=(1, 191)), T0 + 0.2),
              StreamsFallback)


def test_no_requests_when_disabled():
    s = Session(SessionConfig(request_streams=False, rates_hz=RATES))
    out = s.receive(heartbeat(), T0)
    assert of(out, AutopilotFound) and not sent(out) and not of(out, StreamsRequested)
    s.receive(attitude(1000), T0 + 5.0)
    assert not of(s.tick(T0 + 5.0), StreamsFallback)


# --------------------------------------------------------------------- our HEARTBEAT
def test_our_heartbeat_at_1_hz_once_an_autopilot_is_followed():
    s = Session(CFG)
    assert s.tick(T0) == []  # nobody to talk to yet
    s.receive(heartbeat(), T0)
    beats = []
    for i in range(31):
        t = T0 + 0.1 * i
        s.receive(heartbeat(), t)
        beats += sent(s.tick(t, MAV_STATE_ACTIVE if i > 15 else MAV_STATE_STANDBY),
                      "heartbeat")
    assert [(m.type, m.autopilot) for m in beats] == [(18, 8)] * 4  # at 0, 1, 2, 3 s
    assert [m.system_status for m in beats] == [3, 3, 4, 4]
    assert not sent(Session(SessionConfig(heartbeat_hz=0.0)).tick(T0), "heartbeat")


# --------------------------------------------------------------------- loss and reboot
def test_heartbeat_loss_once_then_back_with_a_new_request():
    s = found()
    s.receive(heartbeat(), T0 + 1.0)
    assert not of(s.tick(T0 + 4.0), AutopilotLost)  # 3.0 s: not yet
    out = s.tick(T0 + 4.2)
    [lost] = of(out, AutopilotLost)
    assert lost.silent_s == pytest.approx(3.2)
    [n] = of(out, Notice)
    assert (n.level, n.text) == (logging.WARNING, "autopilot 1 heartbeat lost (3.2 s silent)")
    assert not of(s.tick(T0 + 9.0), AutopilotLost)  # reported once
    assert s.autopilot.lost and s.autopilot.losses == 1
    back = s.receive(heartbeat(), T0 + 10.0)
    assert [type(a) for a in back[:2]] == [Notice, AutopilotBack]
    assert back[0].text == "autopilot 1 heartbeat back: requesting the streams again"
    assert len(sent(back, "set_message_interval")) == 3 and of(back, StreamsRequested)
    assert not s.autopilot.lost


def test_the_boot_clock_going_back_is_a_reboot_and_the_streams_are_requested_again():
    s = found()
    assert s.receive(attitude(100_000), T0 + 0.1) == []
    assert s.receive(attitude(99_200), T0 + 0.2) == []  # out of order by 0.8 s: no reboot
    assert s.receive(raw_imu(100_100_000), T0 + 0.3) == []  # time_usec, same clock
    out = s.receive(attitude(2_000), T0 + 0.4)
    assert [type(a) for a in out[:2]] == [Notice, AutopilotRebooted]
    assert out[0].text == "autopilot reboot (its clock went back): requesting the streams again"
    assert len(sent(out, "set_message_interval")) == 3 and of(out, StreamsRequested)
    assert s.autopilot.reboots == 1
    assert s.receive(attitude(3_000), T0 + 1.4) == []  # the new clock runs on
    # a reboot restarts the ACK wait: no fallback 1.5 s after the first request ...
    assert not of(s.tick(T0 + 1.5), StreamsFallback)
    s.receive(attitude(4_000), T0 + 1.85)
    assert of(s.tick(T0 + 1.9), StreamsFallback)  # ... but 1.5 s after the new one
    # another component's clock is not the autopilot's
    assert s.receive(attitude(10, compid=42), T0 + 2.0) == []


# --------------------------------------------------------------------- stream rates
def _feed(s: Session, t0: float, t1: float, hz: dict[str, float]) -> None:
    """Messages of the autopilot at the given rates between t0 and t1, with its
    HEARTBEAT at 1 Hz."""
    hz = {**hz, "HEARTBEAT": 1.0}
    events = sorted((t0 + k / r, n) for n, r in hz.items() for k in range(int((t1 - t0) * r)))
    for t, name in events:
        if name == "HEARTBEAT":
            s.receive(heartbeat(), t)
            continue
        boot_ms = int((t - T0) * 1000) + 10_000
        msg = attitude(boot_ms) if name == "ATTITUDE" else (
            raw_imu(boot_ms * 1000) if name == "RAW_IMU" else frame(
                1, 1, mavlink.MAVLink_global_position_int_message(boot_ms, 0, 0, 0, 0, 0, 0,
                                                                   0, 0)))
        s.receive(msg, t)


def test_a_slow_stream_is_reported_once_and_its_recovery_noticed():
    s = found()
    s.receive(ack(0), T0)
    s.receive(ack(0), T0)
    s.receive(ack(0), T0)
    ok = {"RAW_IMU": 25.0, "GLOBAL_POSITION_INT": 10.0}
    _feed(s, T0, T0 + 2.9, {**ok, "ATTITUDE": 5.0})
    assert not of(s.tick(T0 + 2.9), StreamSlow)  # settle 1 s + window 2 s not over yet
    _feed(s, T0 + 2.9, T0 + 3.1, {**ok, "ATTITUDE": 5.0})
    out = s.tick(T0 + 3.1)
    assert [(a.name, a.requested_hz) for a in of(out, StreamSlow)] == [("ATTITUDE", 25.0)]
    [n] = of(out, Notice)
    assert n.level == logging.WARNING and n.text.startswith("stream ATTITUDE too slow: ")
    assert n.text.endswith(" Hz received, 25 Hz requested")
    rates = s.stream_rates(T0 + 3.1)
    assert rates["ATTITUDE"]["slow"] and not rates["RAW_IMU"]["slow"]
    assert rates["GLOBAL_POSITION_INT"]["requested_hz"] == 10.0
    _feed(s, T0 + 3.1, T0 + 3.3, {**ok, "ATTITUDE": 5.0})
    assert not of(s.tick(T0 + 3.3), StreamSlow)  # once
    _feed(s, T0 + 3.3, T0 + 5.5, {**ok, "ATTITUDE": 25.0})
    out = s.tick(T0 + 5.5)
    assert [(a.level, a.text) for a in of(out, Notice)] == [
        (NOTICE, "stream ATTITUDE at 25.0 Hz again")]
    assert s.streams["ATTITUDE"].slow_reports == 1


def test_streams_are_not_judged_while_the_autopilot_is_silent():
    s = found()
    for _ in range(3):
        s.receive(ack(0), T0)
    _feed(s, T0, T0 + 2.0, {"RAW_IMU": 25.0})
    # 0.6 s of silence: a source going away, not three slow streams
    assert not of(s.tick(T0 + 3.6), StreamSlow)
    assert not of(s.tick(T0 + 3.6), Notice)


# --------------------------------------------------------------------- sans-I/O
def test_the_session_imports_no_io_and_no_clock():
    tree = ast.parse(Path(session_mod.__file__).read_text())
    mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    mods |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    allowed = {"__future__", "logging", "collections", "collections.abc", "dataclasses",
               "typing"}
    assert {m for m in mods if not m.startswith("synthair_companion.mavlink.")} <= allowed
