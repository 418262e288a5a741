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
    CONFIRM_FRAMES,
    NOTICE,
    AutopilotBack,
    AutopilotFound,
    AutopilotLost,
    AutopilotRebooted,
    Deliver,
    LogLine,
    Notice,
    SendMessage,
    Session,
    SessionConfig,
    StreamsFallback,
    StreamSlow,
    StreamsRequested,
)
from synthair_companion.mavlink.timebase import (
    JUMP,
    ON_CLOCK,
    REBOOT_FRAMES,
    BootClock,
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


def vfr_hud(sysid: int = 1, compid: int = 1):
    """A message without a boot clock (it cannot move the session's)."""
    return frame(sysid, compid, mavlink.MAVLink_vfr_hud_message(20.0, 20.0, 90, 50, 100.0,
                                                                0.0))


def acts(actions) -> list:
    """The actions other than the frames to decode."""
    return [a for a in actions if not isinstance(a, Deliver)]


def delivered(actions) -> list:
    return [m for a in actions if isinstance(a, Deliver) for m, _ in a.frames]


def confirm(s: Session, t: float = T0, sysid: int = 1, compid: int = 1, link: str = "",
            peer=None) -> list:
    """An autopilot HEARTBEAT and the run of frames that confirms it, all from one
    source 10 ms apart; the actions of them all."""
    out = s.receive(heartbeat(sysid, compid), t, link, peer)
    for k in range(1, CONFIRM_FRAMES):
        out += s.receive(vfr_hud(sysid, compid), t + 0.01 * k, link, peer)
    return out


def found(cfg: SessionConfig = CFG, t: float = T0) -> Session:
    """A session following system 1 component 1, confirmed at ``t`` (its HEARTBEAT
    came at ``t - CONFIRMED_AFTER``)."""
    s = Session(cfg)
    assert of(confirm(s, t - CONFIRMED_AFTER), AutopilotFound)
    return s


CONFIRMED_AFTER = 0.01 * (CONFIRM_FRAMES - 1)


# --------------------------------------------------------------------- identification
def test_the_first_autopilot_heartbeat_is_followed_and_its_streams_requested():
    s = Session(CFG)
    assert acts(s.receive(heartbeat(mav_type=mavlink.MAV_TYPE_GCS), T0)) == []
    assert acts(s.receive(heartbeat(autopilot=mavlink.MAV_AUTOPILOT_INVALID), T0)) == []
    assert acts(s.receive(attitude(5000), T0)) == [] and s.autopilot is None
    out = confirm(s, T0 + 0.1, link="link0:udpin")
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
    assert acts(confirm(s, T0, sysid=1)) == [] and s.autopilot is None
    assert of(confirm(s, T0 + 1.0, sysid=2), AutopilotFound)
    assert s.autopilot.system_id == 2


def test_spoofed_heartbeats_of_another_system_or_component_do_not_capture_it():
    s = found()
    for spoof in (heartbeat(sysid=7), heartbeat(sysid=1, compid=42)):
        assert acts(s.receive(spoof, T0 + 2.0)) == []
    assert (s.autopilot.system_id, s.autopilot.component_id) == (1, 1)
    # the spoofs did not keep it alive
    assert s.autopilot.last_heartbeat == T0 - CONFIRMED_AFTER
    s.receive(attitude(1000), T0 + 3.05)  # ... its telemetry does not either
    out = s.tick(T0 + 3.1)
    assert [a.silent_s for a in of(out, AutopilotLost)] == [pytest.approx(3.1 + CONFIRMED_AFTER)]
    # lost: a spoof does not bring it back (no re-request), its own HEARTBEAT does
    assert acts(s.receive(heartbeat(sysid=1, compid=42), T0 + 4.0)) == []
    assert acts(s.receive(heartbeat(sysid=7), T0 + 4.0)) == []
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


A, B = ("127.0.0.1", 5760), ("127.0.0.1", 40000)  # the autopilot's address, another


def test_one_spoofed_heartbeat_before_the_autopilot_does_not_capture_it():
    s = Session(CFG)
    assert acts(s.receive(heartbeat(sysid=42), T0, "udp", B)) == []
    out = confirm(s, T0 + 0.5, link="udp", peer=A)
    assert of(out, AutopilotFound) and s.autopilot.system_id == 1
    assert (s.autopilot.link, s.autopilot.peer) == ("udp", A)
    # the spoof's HEARTBEAT was held and dropped, never delivered
    assert [m.get_header().srcSystem for m in delivered(out)] == [1] * CONFIRM_FRAMES
    assert s.counters["unconfirmed"] == 1
    # its later frames are another system's: ignored, even a run of them
    assert delivered(confirm(s, T0 + 1.0, sysid=42, link="udp", peer=B)) == []
    assert s.autopilot.system_id == 1


def test_the_held_frames_are_delivered_in_order_with_the_confirmation():
    s = Session(CFG)
    sent_frames = [heartbeat()] + [attitude(1000 + 10 * k) for k in range(CONFIRM_FRAMES - 1)]
    outs = [s.receive(m, T0 + 0.01 * k, "udp", A) for k, m in enumerate(sent_frames)]
    assert all(delivered(o) == [] for o in outs[:-1])  # held until the run is complete
    assert delivered(outs[-1]) == sent_frames
    assert delivered(s.receive(attitude(1100), T0 + 0.2, "udp", A))[0].time_boot_ms == 1100


def test_frames_claiming_the_autopilot_from_another_address_are_dropped_and_counted():
    s = Session(CFG)
    confirm(s, T0, link="udp", peer=A)
    out = s.receive(attitude(5000), T0 + 0.5, "udp", B)
    assert out == [] and s.counters["foreign_source"] == 1
    # nor does its HEARTBEAT keep the autopilot alive, nor a run of them win it over
    for k in range(2 * CONFIRM_FRAMES):
        assert s.receive(heartbeat(), T0 + 0.5 + 0.1 * k, "udp", B) == []
    assert s.counters["foreign_source"] == 1 + 2 * CONFIRM_FRAMES
    assert of(s.tick(T0 + 3.1), AutopilotLost)
    assert (s.autopilot.link, s.autopilot.peer) == ("udp", A)


def test_a_lost_autopilot_comes_back_from_a_new_address_only_by_a_new_confirmation():
    s = Session(CFG)
    confirm(s, T0, link="udp", peer=A)
    assert of(s.tick(T0 + 3.2), AutopilotLost)
    assert delivered(s.receive(heartbeat(), T0 + 4.0, "udp", B)) == []  # held
    out = confirm(s, T0 + 4.0, link="udp", peer=B)
    assert of(out, AutopilotBack) and not s.autopilot.lost
    assert (s.autopilot.link, s.autopilot.peer) == ("udp", B)
    assert len(delivered(out)) == CONFIRM_FRAMES + 1  # the HEARTBEAT before it too
    assert s.receive(vfr_hud(), T0 + 4.5, "udp", A) == []  # the old address is foreign now


def test_a_lost_autopilot_is_never_replaced_by_another_system():
    s = Session(CFG)
    confirm(s, T0, link="udp", peer=A)
    assert of(s.tick(T0 + 3.2), AutopilotLost)
    out = confirm(s, T0 + 4.0, sysid=7, link="udp", peer=B)  # a whole confirming run
    assert not of(out, AutopilotFound) and delivered(out) == []
    assert s.autopilot.system_id == 1 and s.autopilot.lost


def test_a_flood_of_single_heartbeats_does_not_keep_the_autopilot_unconfirmed():
    s = Session(CFG)
    s.receive(heartbeat(), T0, "udp", A)
    for k in range(1, CONFIRM_FRAMES):
        for spoof in range(50):  # 50 systems, one HEARTBEAT each, between its frames
            s.receive(heartbeat(sysid=100 + spoof), T0 + 0.01 * k, "udp", B)
        out = s.receive(vfr_hud(), T0 + 0.01 * k, "udp", A)
    assert of(out, AutopilotFound) and s.autopilot.system_id == 1


def test_a_flood_of_one_message_type_is_not_delivered_while_it_lasts_and_counted():
    s = found()  # ATTITUDE requested at 25 Hz: a flood is over 250 per second
    t = T0
    for k in range(50):  # 2 s at the requested rate: delivered
        t = T0 + 0.04 * k
        assert delivered(s.receive(attitude(10_000 + 40 * k), t))
    # 10 kHz, on the autopilot's clock too (0.1 ms apart)
    outs = [s.receive(frame(1, 1, mavlink.MAVLink_attitude_message(
        12_000 + k // 10, 0, 0, 0, 0, 0, 0)), t + 1e-4 * k) for k in range(1, 2001)]
    # delivered until 250 came within one second (25 of them before the flood)
    n = sum(bool(delivered(o)) for o in outs)
    assert 220 <= n <= 230 and all(delivered(o) for o in outs[:n])
    assert s.counters["flood_spells"] == 1 and s.counters["flooded"] == 2000 - n
    [n] = [a for o in outs for a in of(o, Notice)]
    assert n.level == logging.WARNING and n.text.startswith("ATTITUDE flood")
    # other types still flow; after the flood, ATTITUDE does again
    assert delivered(s.receive(vfr_hud(), t + 0.3))
    out = s.receive(attitude(13_500), t + 1.5)
    assert delivered(out) and [a.text for a in of(out, Notice)] == ["ATTITUDE flood over"]
    assert s.counters["flood_spells"] == 1
    # the same stream replayed 20 times faster than flown is no flood
    s = found()
    assert all(delivered(s.receive(attitude(20_000 + 40 * k), T0 + 0.002 * k))
               for k in range(1000))
    assert s.counters["flood_spells"] == 0


# --------------------------------------------------------------------- COMMAND_ACK
def test_accepted_acks_for_every_request_mean_no_fallback():
    s = found()
    for _ in RATES:
        assert acts(s.receive(ack(mavlink.MAV_RESULT_ACCEPTED), T0 + 0.2)) == []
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
    assert acts(s.receive(ack(mavlink.MAV_RESULT_DENIED), T0 + 0.3)) == []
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
        assert acts(s.receive(ack(mavlink.MAV_RESULT_ACCEPTED, target=target), T0 + 0.1)) == []
        assert acts(s.receive(ack(mavlink.MAV_RESULT_DENIED, target=target), T0 + 0.1)) == []
    s.receive(attitude(1000), T0 + 1.4)
    assert of(s.tick(T0 + 1.5), StreamsFallback)  # no ACK of ours: the timeout's
    s = found()
    for target in ((1, 191), (0, 191), (1, 0)):
        assert acts(s.receive(ack(mavlink.MAV_RESULT_ACCEPTED, target=target), T0 + 0.2)) == []
    s.receive(attitude(2000), T0 + 1.9)
    assert not of(s.tick(T0 + 2.0), StreamsFallback)
    s = found()
    assert of(s.receive(ack(mavlink.MAV_RESULT_DENIED, target=(1, 191)), T0 + 0.2),
              StreamsFallback)


def test_no_requests_when_disabled():
    s = Session(SessionConfig(request_streams=False, rates_hz=RATES))
    out = confirm(s, T0)
    assert of(out, AutopilotFound) and not sent(out) and not of(out, StreamsRequested)
    s.receive(attitude(1000), T0 + 5.0)
    assert not of(s.tick(T0 + 5.0), StreamsFallback)


# --------------------------------------------------------------------- our HEARTBEAT
def test_our_heartbeat_at_1_hz_once_an_autopilot_is_followed():
    s = Session(CFG)
    assert s.tick(T0) == []  # nobody to talk to yet
    confirm(s, T0 - 0.1)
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


def system_time(boot_ms: int):
    return frame(1, 1, mavlink.MAVLink_system_time_message(0, boot_ms))


def test_one_old_frame_is_no_reboot_and_a_run_on_the_new_clock_with_a_heartbeat_is():
    s = found()
    assert acts(s.receive(attitude(100_000), T0 + 0.1)) == []
    assert acts(s.receive(attitude(99_200), T0 + 0.2)) == []  # out of order by 0.8 s
    assert acts(s.receive(raw_imu(100_100_000), T0 + 0.3)) == []  # time_usec, same clock
    # one replayed old frame, then the clock goes on: nothing happens
    assert acts(s.receive(attitude(2_000), T0 + 0.4)) == []
    assert acts(s.receive(attitude(100_400), T0 + 0.5)) == []
    # the new clock for 0.5 s, but no HEARTBEAT nor SYSTEM_TIME: not yet
    for k in range(13):
        assert acts(s.receive(attitude(2_000 + 40 * k), T0 + 0.6 + 0.04 * k)) == []
    assert s.autopilot.reboots == 0
    s.receive(heartbeat(), T0 + 1.1)  # its HEARTBEAT during the run
    out = s.receive(attitude(2_520), T0 + 1.12)
    assert [type(a) for a in out[:2]] == [Notice, AutopilotRebooted]
    assert out[0].text == ("autopilot reboot (its clock went back and stayed back): "
                           "requesting the streams again")
    assert len(sent(out, "set_message_interval")) == 3 and of(out, StreamsRequested)
    assert s.autopilot.reboots == 1
    assert acts(s.receive(attitude(3_400), T0 + 2.04)) == []  # the new clock runs on
    # a reboot restarts the ACK wait: no fallback 1.5 s after the first request ...
    assert not of(s.tick(T0 + 1.5), StreamsFallback)
    s.receive(attitude(4_000), T0 + 2.6)
    assert not of(s.tick(T0 + 2.6), StreamsFallback)
    assert of(s.tick(T0 + 2.65), StreamsFallback)  # ... but 1.5 s after the new one
    # another component's clock is not the autopilot's
    assert acts(s.receive(attitude(10, compid=42), T0 + 2.6)) == []


def test_a_system_time_on_the_new_clock_is_evidence_too():
    s = found()
    s.receive(attitude(100_000), T0 + 0.1)
    outs = [s.receive(system_time(1_000), T0 + 0.2)]
    outs += [s.receive(attitude(1_000 + 100 * k), T0 + 0.2 + 0.1 * k) for k in range(1, 6)]
    assert [len(of(o, AutopilotRebooted)) for o in outs] == [0, 0, 0, 0, 0, 1]


def test_old_frames_interleaved_with_the_live_clock_never_make_a_reboot():
    # a flood of replayed frames, HEARTBEATs among them, between the autopilot's own
    s = found()
    for k in range(200):
        t = T0 + 0.02 * k
        s.receive(attitude(100_000 + 20 * k), t)
        for j in range(REBOOT_FRAMES + 2):
            s.receive(heartbeat() if j == 2 else attitude(5_000 + 20 * k + j), t + 0.001)
    assert s.autopilot.reboots == 0 and not s.autopilot.lost


def test_the_boot_clock_rule():
    c = BootClock()
    assert c.read(100.0, 1000.0) == ON_CLOCK
    assert c.read(99.5, 1000.1) == ON_CLOCK  # out of order within REBOOT_STEP_S
    assert c.read(100.2, 1000.2) == ON_CLOCK
    # 2 h ahead: held out, and the clock stays
    assert c.read(100.2 + 7200, 1000.3) == JUMP and c.last_s == 100.2
    assert c.read(100.4, 1000.4) == ON_CLOCK
    # ahead by the arrival time passed (a link outage) is the clock
    assert c.read(130.4, 1030.4) == ON_CLOCK
    # the clock ahead for good (frames lost while replayed fast): a run with evidence
    verdicts = [c.read(200.0 + 0.1 * k, 1030.5 + 0.1 * k) for k in range(REBOOT_FRAMES)]
    assert verdicts == [JUMP] * REBOOT_FRAMES  # no HEARTBEAT yet
    c.heartbeat()
    assert c.read(200.5, 1031.0) == ON_CLOCK and c.resyncs == 1 and c.last_s == 200.5
    assert c.jumps == 1 + REBOOT_FRAMES
    # a fast run with evidence, but over less than REBOOT_SPAN_S: still held out
    c.heartbeat()
    assert [c.read(10.0 + 0.01 * k, 1031.01 + 0.01 * k) for k in range(20)] == [JUMP] * 20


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
