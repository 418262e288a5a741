#!/usr/bin/env python3
"""The daemon under hostile input (issue 18's budget), sans sockets: the shared real
flight replayed at 4x into ``synthair run``'s Daemon (its UDP link's datagram entry,
its housekeeping tick, a clock of ours), once clean and once with every attack:

* from another port: garbage datagrams (random bytes) and replayed frames of the
  flight (HEARTBEATs among them), ``--garbage`` in all (200,000);
* from the autopilot's own address and system id: frames with NaN, inf and 1e30
  fields, single frames jumping its clock 2 h ahead and 60 s back, and a spell of
  ATTITUDE at 10 kHz with a wrong attitude (1 s of wall time at log time 60 s).

The attacks start 10 s into the log, once the daemon follows the autopilot: an
attacker who speaks first with a copy of a real autopilot's stream, from an address of
its own, is indistinguishable from one (``mavlink.system_id`` and signing are the
answer to that). Printed against the budget: false PITOT FAIL, sensor faults raised by
the garbage, AIRSPEED per second of log time, COMMAND_LONG sent, and the estimate
against the clean run outside the flood spell.

    .venv/bin/python tools/hostile.py [--garbage N] [--seed S]
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "tests" / "data" / "alfa_carbonz_2018-07-18_engine_failure.tlog"
SPEED = 4.0
AUTOPILOT = ("127.0.0.1", 14555)
ATTACKER = ("127.0.0.1", 40000)
#: log seconds: the attacks start here, and the 10 kHz spell is here for 1 s of wall
ATTACK_FROM_S = 10.0
FLOOD_AT_S, FLOOD_WALL_S, FLOOD_HZ = 60.0, 1.0, 10_000.0
#: the issue's budget
BUDGET = {"false_pitot_fail": 0, "garbage_sensor_faults": 0, "airspeed_hz": 9.5,
          "command_long": 10, "estimate_error_mps": 1.0}
#: AIRSPEED (295) and COMMAND_LONG (76) message ids
AIRSPEED_ID, COMMAND_LONG_ID = 295, 76


@dataclass
class Run:
    steps: dict[float, float] = field(default_factory=dict)  # sample time -> airspeed
    events: list = field(default_factory=list)
    airspeed: int = 0
    command_long: int = 0
    log_span_s: float = 0.0
    t0_s: float = 0.0  # the daemon's clock at the log's first frame
    notices: list = field(default_factory=list)  # (log seconds, text)
    health: dict = field(default_factory=dict)
    wall_s: float = 0.0


def _msg_id(frame: bytes) -> int:
    if frame[0] == 0xFD:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    return frame[5]


def _hostile_frames(sysid: int, boot_ms: int, rnd: random.Random) -> list[bytes]:
    """CRC-valid frames of the autopilot's system with NaN, inf or 1e30 fields, or its
    clock jumped (2 h ahead, 60 s back)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    nan, inf = float("nan"), float("inf")
    bad = rnd.choice((nan, inf, -inf, 1e30))
    msgs = [
        mavlink.MAVLink_attitude_message(boot_ms, bad, 0.0, bad, 0.0, 0.0, 0.0),
        mavlink.MAVLink_attitude_message(boot_ms + 7_200_000, 0.3, 0.1, 1.0, 0, 0, 0),
        mavlink.MAVLink_attitude_message(max(0, boot_ms - 60_000), 0.3, 0.1, 1.0, 0, 0, 0),
        mavlink.MAVLink_global_position_int_message(boot_ms, 0, 0, 0, 0, 30000, 30000, 0, 0),
        mavlink.MAVLink_vfr_hud_message(bad, bad, 0, 50, 0.0, 0.0),
    ]
    return [bytes(m.pack(mav)) for m in msgs]


def _schedule(frames, attack: str, n_garbage: int, seed: int):
    """(wall time, address, datagram) in order: the flight at SPEED, and the attacks
    (``attack``: "" none, "foreign" from another port only, "all")."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    t0 = frames[0][0]
    out = [((t - t0) / SPEED, AUTOPILOT, raw) for t, raw in frames]
    if not attack:
        return out
    rnd = random.Random(seed)
    wall_end = out[-1][0]
    a0 = ATTACK_FROM_S / SPEED
    raws = [raw for _, raw in frames]
    for _ in range(n_garbage):  # from another port
        w = rnd.uniform(a0, wall_end)
        if rnd.random() < 0.5:
            data = rnd.randbytes(rnd.randint(1, 280))
        else:
            data = rnd.choice(raws)
        out.append((w, ATTACKER, data))
    if attack == "foreign":
        out.sort(key=lambda x: x[0])
        return out
    # from the autopilot's own address: its system id, read from the flight's HEARTBEAT
    mav = mavlink.MAVLink(None)
    sysid = next(m.get_srcSystem() for _, raw in frames
                 if (m := mav.parse_char(raw)) is not None and m.get_type() == "HEARTBEAT")
    boot = []
    for t, raw in frames:
        m = mav.parse_char(raw)
        if m is not None and m.get_type() == "ATTITUDE":
            boot.append(((t - t0) / SPEED, m.time_boot_ms))
    for k, (w, ms) in enumerate(boot):
        if w >= a0 and k % 10 == 0:  # a few per second
            for j, data in enumerate(_hostile_frames(sysid, ms, rnd)):
                out.append((w + 1e-4 * (j + 1), AUTOPILOT, data))
    m1 = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    fw = FLOOD_AT_S / SPEED
    ms = next(ms for w, ms in boot if w >= fw)
    for k in range(int(FLOOD_WALL_S * FLOOD_HZ)):
        w = fw + k / FLOOD_HZ
        att = mavlink.MAVLink_attitude_message(ms + int(1000 * SPEED * k / FLOOD_HZ), 1.0,
                                               -0.5, 2.0, 0.0, 0.0, 0.0)
        out.append((w, AUTOPILOT, bytes(att.pack(m1))))
    out.sort(key=lambda x: x[0])
    return out


def run(attack: str, n_garbage: int = 200_000, seed: int = 1, log: Path = LOG) -> Run:
    """The flight through the daemon: ``attack`` "" (clean), "foreign" (garbage and
    replays from another port) or "all" (module doc)."""
    from synthair_companion.commands.replay import load_frames
    from synthair_companion.service.daemon import Daemon
    from synthair_companion.settings.profile import load_profile
    from synthair_companion.settings.service import ServiceConfig

    frames, _ = load_frames(log)
    sched = _schedule(frames, attack, n_garbage, seed)
    now = [1.9e9]
    base = now[0]
    cfg = ServiceConfig.model_validate({"mavlink": {"links": ["udpin:127.0.0.1:0"]},
                                        "zenoh": {"enabled": False}})
    d = Daemon(load_profile("fixedwing"), cfg, clock=lambda: now[0])
    link = d._links[0]
    out = Run(log_span_s=frames[-1][0] - frames[0][0], t0_s=base)

    def write(frame: bytes) -> bool:  # the socket, as the autopilot would read it
        mid = _msg_id(frame)
        out.airspeed += mid == AIRSPEED_ID
        out.command_long += mid == COMMAND_LONG_ID
        return True

    from synthair_companion.links import LinkState

    link._write = write
    link.peers = lambda: [AUTOPILOT]
    link._set_state(LinkState.LISTENING, "bound (the hostile-input harness)")
    d.on_step.append(lambda res, rx: out.steps.__setitem__(round(res.t_s, 4),
                                                           res.airspeed_mps))
    d.on_event.append(lambda ev, rx, sent: out.events.append(ev))
    wall0 = time.perf_counter()
    next_tick = 0.0
    for w, addr, data in sched:
        while next_tick <= w:  # the housekeeping task, every 0.1 s
            now[0] = base + next_tick
            d._tick(now[0])
            next_tick += 0.1
        now[0] = base + w
        link.on_datagram(data, addr)
    out.wall_s = time.perf_counter() - wall0
    out.health = d.health(now[0])
    out.notices = [(round((t - base) * SPEED, 1), text) for t, text in d.notices]
    return out


def _new_sensor_faults(clean: Run, r: Run) -> list:
    """Sensor faults (not the pitot's) the clean run did not raise."""
    clean_kinds = {(e.kind, e.criterion) for e in clean.events if e.state == "detected"}
    return [e for e in r.events if e.state == "detected" and e.kind != "pitot_fault"
            and (e.kind, e.criterion) not in clean_kinds]


def compare(clean: Run, foreign: Run, hostile: Run) -> dict:
    """The budget's numbers: the sensor faults of the run attacked from another port
    only; the rest of the run attacked by everything, against the clean one."""
    def failed(r: Run, kind: str) -> list:
        return [e for e in r.events if e.kind == kind and e.state == "detected"
                and e.stage == "failed"]

    sensor = _new_sensor_faults(clean, foreign)
    t0 = min(clean.steps)
    flood = (t0 + FLOOD_AT_S - 1.0, t0 + FLOOD_AT_S + FLOOD_WALL_S * SPEED + 5.0)
    errs = [abs(v - clean.steps[t]) for t, v in hostile.steps.items()
            if t in clean.steps and not flood[0] <= t <= flood[1]]
    return {
        "false_pitot_fail": len(failed(hostile, "pitot_fault")) - len(failed(clean,
                                                                             "pitot_fault")),
        "garbage_sensor_faults": len(sensor),
        "airspeed_hz": hostile.airspeed / hostile.log_span_s,
        "command_long": hostile.command_long,
        "estimate_error_mps": max(errs) if errs else math.inf,
        "steps_compared": len(errs),
        "steps_clean": len(clean.steps),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--garbage", type=int, default=200_000,
                    help="datagrams from another port (default 200000)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    import logging

    logging.getLogger("synthair").setLevel(logging.ERROR)
    clean = run("")
    foreign = run("foreign", args.garbage, args.seed)
    hostile = run("all", args.garbage, args.seed)
    got = compare(clean, foreign, hostile)
    print(f"the real flight ({clean.log_span_s:.0f} s) at {SPEED:g}x: clean {clean.wall_s:.1f} s, "
          f"attacked {hostile.wall_s:.1f} s of CPU; {got['steps_compared']} of "
          f"{got['steps_clean']} steps compared")
    print(f"{'':38s} {'clean':>8s} {'attacked':>9s} {'budget':>8s}")
    ok = True
    rows = [("false PITOT FAIL", "false_pitot_fail", 0, "<="),
            ("sensor faults (garbage, another port)", "garbage_sensor_faults", 0, "<="),
            ("AIRSPEED [Hz of log time]", "airspeed_hz", clean.airspeed / clean.log_span_s, ">="),
            ("COMMAND_LONG sent", "command_long", clean.command_long, "<="),
            ("estimate vs clean [m/s]", "estimate_error_mps", 0.0, "<=")]
    for name, key, base, op in rows:
        v, b = got[key], BUDGET[key]
        good = v <= b if op == "<=" else v >= b
        ok &= good
        print(f"{name:38s} {base:8.2f} {v:9.2f} {op}{b:<7g} {'ok' if good else 'OVER'}")
    c = hostile.health["counters"]
    print("attacked run's counters: " + ", ".join(
        f"{k} {c[k]}" for k in ("bad_frames", "foreign_system", "session_foreign_source",
                                "session_flood_spells", "session_flooded",
                                "rejected_samples") if k in c))
    print("rejected samples: " + ", ".join(f"{k} {v}" for k, v in
                                           sorted(hostile.health["rejected"].items())))
    t0 = clean.t0_s
    for name, r in (("another port", foreign), ("everything", hostile)):
        for e in _new_sensor_faults(clean, r):
            print(f"  attacked by {name} only: {e.kind} {e.criterion} ({e.stage}) "
                  f"{(e.t_s - t0) * SPEED:.1f} s into the log")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
