"""``synthair run`` (service/daemon.py) end to end on UDP loopback: the real flight
replayed at 4x into the daemon, with a pitot fault injected into the replayed bytes.

- our AIRSPEED / NAMED_VALUE_FLOAT / WIND_COV / HEARTBEAT arrive at the configured
  rates (the daemon replies to the peer it heard, i.e. the replay link);
- the pitot failure STATUSTEXT (CRITICAL) leaves within 50 ms of the datagram that
  completed the detection, so it arrives within the monitor's detection time + 50 ms
  of the fault's onset; the recovery NOTICE follows;
- the daemon's estimates equal ``process_tlog`` on the same bytes;
- MAVSDK as an independent GCS on a mirror link receives our STATUSTEXT;
- killing and restarting the source: heartbeat loss reported, streams re-requested
  (COMMAND_LONG SET_MESSAGE_INTERVAL observed), estimation resumes;
- the command line: ``--help``, a bad config (exit 2 naming the field), SIGTERM.
"""

from __future__ import annotations

import asyncio
import io
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ALFA

from synthair_companion.commands.replay import load_frames, replay
from synthair_companion.faults import rewrite_tlog
from synthair_companion.links import open_link
from synthair_companion.mavlink.session import CONFIRM_FRAMES
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.service.daemon import REJECTED_LOG_S, Daemon
from synthair_companion.settings.profile import load_profile
from synthair_companion.settings.service import ServiceConfig

ROOT = Path(__file__).resolve().parents[2]
LOG = ALFA

SPEED = 4.0
#: Injected fault (seconds from the full log's first record): the pitot reads 0 for
#: 3 s from 50 s, in cruise; replayed window 35-70 s of the flight.
FAULT = "pitot-drop@50/3"
WINDOW = (35.0, 70.0)
ONSET_S = 50.0


def _cut(buf: bytes, start: float, end: float, tmp: Path) -> Path:
    """The records of ``buf`` between ``start`` and ``end`` s as a tlog file."""
    src = tmp / "full.tlog"
    src.write_bytes(buf)
    frames, _ = load_frames(src, start, end)
    out = tmp / "window.tlog"
    out.write_bytes(b"".join(struct.pack(">Q", round(t * 1e6)) + raw for t, raw in frames))
    return out


@pytest.fixture(scope="module")
def faulty_log(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("daemon")
    out = io.BytesIO()
    rewrite_tlog(LOG, out, [FAULT], seed=1)
    return _cut(out.getvalue(), *WINDOW, tmp)


def _config(**over) -> ServiceConfig:
    data = {"mavlink": {"links": ["udpin:127.0.0.1:0"]}, "zenoh": {"enabled": False}}
    for k, v in over.items():
        data.setdefault(k, {}).update(v)
    return ServiceConfig.model_validate(data)


class Source:
    """The replayed autopilot: a udpout link to the daemon that records what it sends
    (monotonic time, raw frame) and what comes back (monotonic time, message)."""

    def __init__(self, port: int) -> None:
        self.link = open_link(f"udpout:127.0.0.1:{port}", clock=time.monotonic)
        self.sent: list[tuple[float, bytes]] = []
        self.got: list[tuple[float, object]] = []
        send = self.link.send

        def recording_send(frame: bytes) -> bool:
            ok = send(frame)
            self.sent.append((time.monotonic(), frame))
            return ok

        self.link.send = recording_send  # type: ignore[method-assign]
        self.link.add_listener(lambda rx: self.got.append((rx.rx_time_s, rx.msg)))

    def of_type(self, mtype: str) -> list[tuple[float, object]]:
        return [(t, m) for t, m in self.got if m.get_type() == mtype]

    def statustexts(self) -> list[tuple[float, int, str]]:
        """(arrival of the last chunk, severity, text) with MAVLink2 chunks joined by
        ``id`` as a GCS does (a chunk shorter than 50 bytes ends the text)."""
        out, parts = [], {}
        for t, m in self.of_type("STATUSTEXT"):
            if m.id == 0:
                out.append((t, m.severity, m.text))
                continue
            parts.setdefault(m.id, []).append(m.text)
            if len(m.text) < 50:
                out.append((t, m.severity, "".join(parts.pop(m.id))))
        return out


def _port(d: Daemon, i: int = 0) -> int:
    return d._links[i].local_address[1]


# --------------------------------------------------------------------- 4x replay run
@pytest.fixture(scope="module")
def run4x(faulty_log, tmp_path_factory):
    """One 4x replay of the faulty window into an in-process daemon."""
    profile = load_profile("kinematic")
    cfg = _config()
    record = io.StringIO()
    steps: list = []
    events: list = []

    async def main():
        d = Daemon(profile, cfg, record=record)
        d.on_step.append(lambda res, rx: steps.append(res))
        d.on_event.append(lambda ev, rx, t: events.append((ev, rx.raw, t)))
        await d.start()
        src = Source(_port(d))
        await src.link.start()
        t0 = time.monotonic()
        stats = await replay(faulty_log, speed=SPEED, link=src.link)
        await asyncio.sleep(0.3)
        wall = time.monotonic() - t0
        await src.link.close()
        await d.close()
        return d, src, stats, wall

    d, src, stats, wall = asyncio.run(asyncio.wait_for(main(), 40))
    return {"daemon": d, "src": src, "stats": stats, "wall": wall, "steps": steps,
            "events": events, "record": record.getvalue(), "profile": profile, "cfg": cfg}


def test_outputs_arrive_at_the_configured_rates(run4x):
    src, d = run4x["src"], run4x["daemon"]
    assert run4x["stats"].dropped == 0
    steps = run4x["steps"]
    assert len(steps) > 250
    span_log = steps[-1].t_s - steps[0].t_s
    aspd = src.of_type("AIRSPEED")
    nvf = src.of_type("NAMED_VALUE_FLOAT")
    names = {m.name for _, m in nvf}
    assert names == {"SYN_ASPD", "SYN_ASIG", "PITOT_RES", "PITOT_FLT"}
    for _, m in aspd + nvf:
        hdr = m.get_header()
        assert (hdr.srcSystem, hdr.srcComponent) == (1, 191)  # vehicle's id, companion
    # log-time rate from our own time_boot_ms: 10 Hz airspeed
    tb = [m.time_boot_ms for _, m in nvf if m.name == "SYN_ASPD"]
    rate_log = (len(tb) - 1) / ((tb[-1] - tb[0]) / 1000.0)
    assert rate_log == pytest.approx(10.0, rel=0.05)
    assert len(aspd) == len(tb) == pytest.approx(span_log * 10.0, rel=0.05)
    # wall rate at 4x: 40 Hz
    ta = [t for t, _ in aspd]
    rate_wall = (len(ta) - 1) / (ta[-1] - ta[0])
    assert rate_wall == pytest.approx(10.0 * SPEED, rel=0.1)
    wind = [m.time_usec for _, m in src.of_type("WIND_COV")]
    wind_rate = (len(wind) - 1) / ((wind[-1] - wind[0]) * 1e-6)
    assert wind_rate == pytest.approx(2.0, rel=0.05)
    hb = [(t, m) for t, m in src.of_type("HEARTBEAT")]
    assert all(m.type == 18 and m.autopilot == 8 for _, m in hb)
    hb_rate = (len(hb) - 1) / (hb[-1][0] - hb[0][0])
    assert hb_rate == pytest.approx(1.0, rel=0.15)  # wall clock
    # the valid estimate's SYN_ASPD values are the daemon's step airspeeds
    vals = [m.value for _, m in nvf if m.name == "SYN_ASPD"]
    assert min(v for v in vals if v == v) > 5.0
    h = d.health()
    assert h["counters"]["handler_errors"] == 0 and h["estimator"]["steps"] == len(steps)
    print(f"\nrates: AIRSPEED {rate_log:.2f} Hz log time ({rate_wall:.1f} Hz wall at "
          f"{SPEED:g}x), WIND_COV {wind_rate:.2f} Hz log, HEARTBEAT {hb_rate:.2f} Hz wall")


def test_pitot_fault_statustext_within_detection_plus_50ms_and_recovery_notice(run4x,
                                                                              faulty_log):
    src, events = run4x["src"], run4x["events"]
    kinds = [(ev.kind, ev.state) for ev, _, _ in events]
    assert kinds == [("pitot_fault", "detected"), ("pitot_fault", "cleared")]
    texts = src.statustexts()
    fail = [(t, sev, x) for t, sev, x in texts if x.startswith("PITOT FAIL")]
    ok = [(t, sev, x) for t, sev, x in texts if x.startswith("PITOT OK again")]
    assert len(fail) == 1 and len(ok) == 1, texts
    assert fail[0][1] == 2 and ok[0][1] == 5  # CRITICAL, NOTICE
    assert re.match(r"PITOT FAIL \w+ -\d+\.\dm/s \d+\.\ds, synth \d+\.\d$", fail[0][2])
    print(f"\n{fail[0][2]!r}\n{ok[0][2]!r}")
    # send time of each replayed frame, by its bytes
    sent_at: dict[bytes, float] = {}
    for t, raw in src.sent:
        sent_at.setdefault(bytes(raw), t)
    frames, _ = load_frames(faulty_log)
    t_first = frames[0][0]
    onset_raw = next(raw for t, raw in frames if t - t_first >= ONSET_S - WINDOW[0])
    onset_wall = sent_at[bytes(onset_raw)]
    det_ev, det_raw, _ = events[0]
    det_wall = sent_at[bytes(det_raw)]
    arrival = fail[0][0]
    delay = arrival - det_wall  # detecting datagram sent -> STATUSTEXT received
    detection = det_wall - onset_wall  # the monitor's detection time, in replay wall time
    print(f"\nSTATUSTEXT: monitor detection {detection * SPEED * 1e3:.0f} ms log "
          f"({detection * 1e3:.1f} ms wall at {SPEED:g}x); detecting datagram -> "
          f"STATUSTEXT {delay * 1e3:.2f} ms; onset -> STATUSTEXT "
          f"{(arrival - onset_wall) * 1e3:.1f} ms wall")
    assert 0 < delay < 0.050
    assert arrival - onset_wall <= detection + 0.050
    assert detection * SPEED < 0.3  # an abrupt drop is caught in < 0.3 s of log time
    # recovery NOTICE likewise as soon as the event pops
    clr_ev, clr_raw, _ = events[1]
    assert 0 < ok[0][0] - sent_at[bytes(clr_raw)] < 0.050
    # PITOT_FLT follows the monitor
    flt = [(t, m.value) for t, m in src.of_type("NAMED_VALUE_FLOAT") if m.name == "PITOT_FLT"]
    assert any(v == 1.0 for t, v in flt if fail[0][0] < t < ok[0][0])
    assert all(v == 0.0 for t, v in flt if t < det_wall or t > ok[0][0] + 0.05)


def test_daemon_estimates_equal_offline_processing(run4x, faulty_log):
    profile, cfg = run4x["profile"], run4x["cfg"]
    mp = MonitoredPipeline(profile, None, cfg.monitors)
    offline_events = []
    off = process_tlog(faulty_log, profile, None, pipeline=mp,
                       on_result=lambda r: offline_events.extend(mp.pop_events()))
    offline_events.extend(mp.pop_events())
    live = run4x["steps"]
    assert len(live) == len(off.results)
    worst = max(abs(a.airspeed_mps - b.airspeed_mps) for a, b in zip(live, off.results,
                                                                        strict=True))
    assert worst < 1e-9
    wind = max(abs(x - y) for a, b in zip(live, off.results, strict=True)
               for x, y in zip(a.wind_ned_mps, b.wind_ned_mps, strict=True))
    assert wind < 1e-9
    # same dynamics on a shifted time base: step intervals equal
    dt_live = [b.t_s - a.t_s for a, b in zip(live[:-1], live[1:], strict=True)]
    dt_off = [b.t_s - a.t_s for a, b in zip(off.results[:-1], off.results[1:], strict=True)]
    assert max(abs(x - y) for x, y in zip(dt_live, dt_off, strict=True)) < 1e-6
    assert [(e.kind, e.state, e.criterion) for e in offline_events] == [
        (e.kind, e.state, e.criterion) for e, _, _ in run4x["events"]]
    # the --record CSV has one row per step, with the same columns as `process`
    rows = run4x["record"].splitlines()
    assert rows[0].startswith("t_s,airspeed_mps,") and len(rows) == len(live) + 1
    print(f"\nequivalence: {len(live)} steps, max |airspeed diff| {worst:.1e} m/s")


# --------------------------------------------------------------------- MAVSDK
def test_mavsdk_gcs_on_a_mirror_link_receives_our_statustext(faulty_log):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.telemetry import StatusTextType, TelemetryAsync

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    gcs_port = s.getsockname()[1]
    s.close()
    cfg = _config(mavlink={"links": ["udpin:127.0.0.1:0", f"udpout:127.0.0.1:{gcs_port}"],
                           "mirror": True})

    async def main():
        mcfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(mcfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{gcs_port}")
            d = Daemon(load_profile("kinematic"), cfg)
            await d.start()
            src = Source(_port(d))
            await src.link.start()
            # the window up to 18 s (53 s of flight: the fault at 50 s, detected)
            task = asyncio.create_task(replay(faulty_log, speed=SPEED, end_s=18.0,
                                              link=src.link))
            try:
                system = await m.first_autopilot(timeout_s=10.0)
                assert system is not None and await system.get_system_id() == 1
                tel = TelemetryAsync(system)
                got: list = []

                async def listen():
                    async for st in tel.subscribe_status_text():
                        got.append(st)

                listener = asyncio.create_task(listen())
                await task
                await asyncio.sleep(0.5)
                listener.cancel()
                return got, d
            finally:
                if not task.done():
                    task.cancel()
                await src.link.close()
                await d.close()

    got, d = asyncio.run(asyncio.wait_for(main(), 40))
    fails = [st for st in got if st.text.startswith("PITOT FAIL")]
    assert fails, [st.text for st in got]
    assert fails[0].type == StatusTextType.CRITICAL
    assert d.router.forwarded[(d._links[0].name, d._links[1].name)] > 1000


# --------------------------------------------------------------------- kill / restart
def test_source_killed_and_restarted_daemon_survives_and_rerequests_streams(faulty_log):
    cfg = _config(mavlink={"heartbeat_timeout_s": 1.0, "peer_timeout_s": 0.6},
                  streams={"settle_s": 0.5, "window_s": 1.0, "ack_timeout_s": 0.5})

    async def main():
        d = Daemon(load_profile("kinematic"), cfg)
        await d.start()
        first = Source(_port(d))
        await first.link.start()
        await replay(faulty_log, speed=SPEED, end_s=8.0, link=first.link)
        await first.link.close()  # the source dies
        steps_before = d.counters["steps"]
        await asyncio.sleep(1.6)
        lost_notices = [t for _, t in d.notices if "heartbeat lost" in t or " lost:" in t]
        assert d.autopilot is not None and d.autopilot.lost
        second = Source(_port(d))  # a new process: new port, the log from the start
        await second.link.start()
        await replay(faulty_log, speed=SPEED, end_s=8.0, link=second.link)
        await asyncio.sleep(0.3)
        await second.link.close()
        await d.close()
        return d, first, second, steps_before, lost_notices

    d, first, second, steps_before, lost = asyncio.run(asyncio.wait_for(main(), 30))
    assert any("heartbeat lost" in t for t in lost)
    assert any("link" in t and "lost" in t for t in lost)  # udpin: no live peer
    assert d.counters["heartbeat_losses"] == 1
    # the restarted log's clock went back: a reboot; streams requested again
    assert d.counters["reboots"] == 1 and d.counters["stream_requests"] >= 2
    for src in (first, second):
        cmds = [m for _, m in src.of_type("COMMAND_LONG") if m.command == 511]
        assert {int(m.param1) for m in cmds} >= {27, 30, 33, 29}  # RAW_IMU, ATTITUDE, ...
        assert all(m.target_system == 1 and m.target_component == 1 for m in cmds)
        # no COMMAND_ACK from a replayed log: the legacy request follows
        assert src.of_type("REQUEST_DATA_STREAM")
    # the streams' received rates are checked (wall clock): ATTITUDE comes at 2.5 Hz in
    # this log, 10 Hz at 4x, below half the 25 Hz requested; RAW_IMU (40 Hz) is fine
    slow = [t for _, t in d.notices if "too slow" in t]
    assert any(t.startswith("stream ATTITUDE too slow") for t in slow), slow
    assert not any("RAW_IMU" in t for t in slow)
    # estimation resumed on the second source
    assert d.counters["steps"] > steps_before + 40
    assert len(second.of_type("AIRSPEED")) > 40
    assert d.counters["handler_errors"] == 0


# --------------------------------------------------------------------- command line
def _synthair(*argv: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "synthair_companion", *argv],
                          capture_output=True, text=True, cwd=ROOT, timeout=30, **kw)


@pytest.mark.concurrent
def test_cli_help_bad_config_and_sigterm(tmp_path):
    h = _synthair("run", "--help")
    assert h.returncode == 0 and "--mavlink" in h.stdout and "--record" in h.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text("[outputs]\nairspeed_hz = -1\n")
    r = _synthair("run", "--config", str(bad))
    assert r.returncode == 2 and "outputs.airspeed_hz" in r.stderr
    bad.write_text('[mavlink]\nlinks = ["bogus:1"]\n')
    r = _synthair("run", "--config", str(bad))
    assert r.returncode == 2 and "mavlink.links" in r.stderr
    r = _synthair("run", "--mavlink", "nope", "--no-zenoh")
    assert r.returncode == 2 and "mavlink.links" in r.stderr
    # starts with no file at all, stops cleanly on SIGTERM
    line, rc, err = _run_then_sigterm()
    assert "started" in line and line.startswith("<6>")
    assert rc == 0 and "stopped:" in err
    # the same with --record on a full disk: reported, and a clean stop
    if os.path.exists("/dev/full"):
        line, rc, err = _run_then_sigterm("--record", "/dev/full",
                                          "--events", str(tmp_path / "e.jsonl"))
        assert rc == 0 and "stopped:" in err and "Traceback" not in err
        assert "No space left on device" in err


def _run_then_sigterm(*args: str) -> tuple[str, int, str]:
    """``synthair run`` on a loopback link without Zenoh (and ``args``), SIGTERM once it
    logged "started": that line, the exit code and the rest of stderr."""
    p = subprocess.Popen([sys.executable, "-m", "synthair_companion", "run", "--mavlink",
                          "udpin:127.0.0.1:0", "--no-zenoh", *args], cwd=ROOT,
                         stderr=subprocess.PIPE, text=True, env={**os.environ})
    try:
        deadline = time.monotonic() + 10
        line = ""
        while time.monotonic() < deadline and "started" not in line:
            line = p.stderr.readline()
        p.send_signal(signal.SIGTERM)
        err = p.communicate(timeout=10)[1]
    finally:
        if p.poll() is None:
            p.kill()
    return line, p.returncode, err


@pytest.mark.concurrent
def test_example_config_is_valid():
    from synthair_companion.settings.service import load_config

    profile, cfg = load_config(ROOT / "config" / "service.example.toml")
    assert cfg.mavlink.links and cfg.outputs.airspeed_hz == 10.0
    assert profile.vehicle.name == cfg.profile


# --------------------------------------------------------------------- service features
async def _serve(d: Daemon, log: Path, end_s: float, during=None) -> Source:
    """Start ``d``, replay ``log`` up to ``end_s`` at 4x into it (``during`` is an
    optional coroutine run alongside), close ``d``; the source."""
    await d.start()
    src = Source(_port(d))
    await src.link.start()
    try:
        jobs = [replay(log, speed=SPEED, end_s=end_s, link=src.link)]
        if during is not None:
            jobs.append(during)
        await asyncio.gather(*jobs)
        await asyncio.sleep(0.3)
    finally:
        await src.link.close()
        await d.close()
    return src


def test_an_exception_in_one_message_is_counted_and_the_loop_goes_on(faulty_log):
    d = Daemon(load_profile("kinematic"), _config())
    feed = d.monitor.feed
    calls = {"n": 0}

    def flaky(s):
        calls["n"] += 1
        if calls["n"] in (50, 51, 150):
            raise RuntimeError("injected")
        return feed(s)

    d.monitor.feed = flaky  # type: ignore[method-assign]
    src = asyncio.run(asyncio.wait_for(_serve(d, faulty_log, 6.0), 20))
    assert calls["n"] > 200 and d.counters["handler_errors"] == 3
    assert d.counters["steps"] > 40 and len(src.of_type("AIRSPEED")) > 40


def test_systemd_ready_watchdog_and_stopping(faulty_log, tmp_path, monkeypatch):
    from synthair_companion.service.notify import Notifier

    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.setblocking(False)
    monkeypatch.setenv("WATCHDOG_USEC", "400000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    d = Daemon(load_profile("kinematic"), _config(), notifier=Notifier(socket_path=path))
    assert d.watchdog_s == pytest.approx(0.4)
    got: list[tuple[float, str]] = []

    async def drain():
        for _ in range(60):
            await asyncio.sleep(0.05)
            while True:
                try:
                    got.append((time.monotonic(), sock.recv(4096).decode()))
                except BlockingIOError:
                    break

    src = asyncio.run(asyncio.wait_for(_serve(d, faulty_log, 8.0, drain()), 20))
    while True:
        try:
            got.append((time.monotonic(), sock.recv(4096).decode()))
        except BlockingIOError:
            break
    sock.close()
    msgs = [m for _, m in got]
    ready = [m for m in msgs if m.startswith("READY=1")]
    assert len(ready) == 1 and "STATUS=following system 1" in ready[0]
    first_ready = next(t for t, m in got if m.startswith("READY=1"))
    assert src.sent[0][0] < first_ready  # only once the autopilot was heard
    assert sum(m == "WATCHDOG=1" for m in msgs) >= 4
    assert msgs[-1].startswith("STOPPING=1")
    # a stuck pipeline (fed, running, no step for stall_s) gets no ping
    now = d.clock()
    d.last_sample_wall, d.last_step_wall = now, now - 10.0
    assert d.monitor.pipeline.running and not d.advancing(now)
    d.last_sample_wall = now - 10.0  # nothing arrives: idle link, not our fault
    assert d.advancing(now)


def test_signing_key_file_signs_outputs_and_rejects_unsigned_input(faulty_log, tmp_path):
    from synthair_companion.mavlink.signing import SigningConfig

    key = bytes(range(32))
    kf = tmp_path / "key"
    kf.write_text(key.hex())
    kf.chmod(0o600)

    # 1. signing on, unsigned accepted: our frames are signed with the key
    d = Daemon(load_profile("kinematic"),
               _config(mavlink={"signing_key_file": str(kf), "reject_unsigned": False}))

    async def signed_run():
        await d.start()
        src = Source(_port(d))
        # the source verifies what it gets and drops anything not signed with the key
        src.link = open_link(f"udpout:127.0.0.1:{_port(d)}", clock=time.monotonic,
                             signing=SigningConfig(key, sign_outgoing=False,
                                                   reject_unsigned=True))
        src.link.add_listener(lambda rx: src.got.append((rx.rx_time_s, rx.msg)))
        raws = []
        src.link.add_listener(lambda rx: raws.append(rx.raw))
        await src.link.start()
        await replay(faulty_log, speed=SPEED, end_s=5.0, link=src.link)
        await asyncio.sleep(0.2)
        await src.link.close()
        await d.close()
        return src, raws

    src, raws = asyncio.run(asyncio.wait_for(signed_run(), 20))
    assert len(src.of_type("AIRSPEED")) > 20
    assert raws and all(r[0] == 0xFD and r[2] & 0x01 for r in raws)  # MAVLink2, signed
    assert src.link.stats.bad_signature == 0 and src.link.stats.unsigned_rejected == 0

    # 2. a key and nothing else (reject_unsigned is the default): the unsigned replayed
    # autopilot is not listened to, and the daemon says so
    assert ServiceConfig().mavlink.reject_unsigned
    d2 = Daemon(load_profile("kinematic"), _config(mavlink={"signing_key_file": str(kf)}))
    asyncio.run(asyncio.wait_for(_serve(d2, faulty_log, 2.0), 20))
    st = d2._links[0].stats
    assert st.unsigned_rejected > 100 and st.rx_frames == 0
    assert d2.autopilot is None and d2.counters["steps"] == 0
    d2._rejections(d2.clock() + REJECTED_LOG_S)  # the housekeeping's look, 10 s on
    [said] = [t for _, t in d2.notices if "only rejected frames" in t]
    assert "unsigned" in said and "signing" in said
    assert d2.health()["counters"]["unsigned_rejected"] == st.unsigned_rejected


def test_msp_output_on_a_serial_port(faulty_log):
    from synthair_companion.outputs.msp import (
        MSP2_SENSOR_AIRSPEED,
        MspV2Parser,
        decode_sensor_airspeed,
    )

    master, slave = os.openpty()
    os.set_blocking(master, False)
    buf = bytearray()
    d = Daemon(load_profile("kinematic"), _config(outputs={"msp_port": os.ttyname(slave)}))
    steps: list = []
    d.on_step.append(lambda res, rx: steps.append((res, d.decoder.eas2tas_at(res.t_s))))

    async def read_pty():
        for _ in range(140):
            await asyncio.sleep(0.05)
            try:
                buf.extend(os.read(master, 65536))
            except BlockingIOError:
                pass

    try:
        # the estimate is valid (and MSP sent) after the 20 s quick convergence
        asyncio.run(asyncio.wait_for(_serve(d, faulty_log, 25.0, read_pty()), 20))
    finally:
        os.close(master)
        os.close(slave)
    frames = MspV2Parser().feed(bytes(buf))
    assert len(frames) == d.counters["msp_sent"] > 20
    assert all(f.function == MSP2_SENSOR_AIRSPEED for f in frames)
    ratio = d.decoder.pitot_ratio
    aspd = [(decode_sensor_airspeed(f.payload).diff_pressure_pa * ratio) ** 0.5 for f in frames]
    # the pressure of an equivalent airspeed: the autopilot multiplies it by EAS2TAS
    valid = [r.airspeed_mps / k for r, k in steps if r.valid]
    assert min(aspd) > 5.0 and all(k > 1.0 for _, k in steps)
    # each one is a valid step's airspeed as EAS (float32 pressure: 1e-5 relative)
    assert all(min(abs(a - v) for v in valid) < 1e-5 * a for a in aspd)


def test_zenoh_republishes_airdata_events_and_health(faulty_log):
    import json

    import zenoh

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    zport = s.getsockname()[1]
    s.close()
    cfg = ServiceConfig.model_validate({
        "mavlink": {"links": ["udpin:127.0.0.1:0"]}, "vehicle_id": "testuav",
        "zenoh": {"enabled": True, "listen": [f"tcp/127.0.0.1:{zport}"]}})
    got: dict[str, list] = {}
    conf = zenoh.Config.from_json5(json.dumps({
        "mode": "peer", "connect": {"endpoints": [f"tcp/127.0.0.1:{zport}"]},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))

    async def main():
        d = Daemon(load_profile("kinematic"), cfg)
        await d.start()
        assert d.zenoh is not None
        session = zenoh.open(conf)
        sub = session.declare_subscriber(
            "synthair/testuav/*", lambda smp: got.setdefault(str(smp.key_expr), []).append(
                json.loads(smp.payload.to_bytes())))
        await asyncio.sleep(0.5)  # declarations propagate
        src = Source(_port(d))
        await src.link.start()
        try:
            await replay(faulty_log, speed=SPEED, end_s=18.0, link=src.link)
            await asyncio.sleep(1.2)
        finally:
            await src.link.close()
            await d.close()
            sub.undeclare()
            session.close()
        return d

    d = asyncio.run(asyncio.wait_for(main(), 30))
    air = got.get("synthair/testuav/airdata", [])
    assert len(air) >= 0.9 * d.counters["airspeed_sent"] > 100
    ev = got.get("synthair/testuav/events", [])
    assert [(e["kind"], e["state"]) for e in ev] == [("pitot_fault", "detected")]
    health = got.get("synthair/testuav/health", [])
    assert health and health[-1]["estimator"]["steps"] > 100
    assert "imu" in health[-1]["inputs"] and health[-1]["links"]


@pytest.mark.concurrent
def test_statustext_wording_and_severity_by_consequence():
    from synthair_companion.monitors.events import Event
    from synthair_companion.service.alerts import event_text

    sev, text = event_text(Event(10.0, "pitot_fault", "detected", "high",
                                 {"residual_mps": -9.83, "held_s": 0.3,
                                  "synthetic_mps": 21.4}), None)
    assert (sev, text) == (2, "PITOT FAIL high -9.8m/s 0.3s, synth 21.4")
    sev, text = event_text(Event(15.0, "pitot_fault", "cleared", "recovered",
                                 {"fault_duration_s": 5.0, "healthy_for_s": 5.0}), None)
    assert sev == 5 and text.startswith("PITOT OK again after 5.0 s")
    # a suspect warns (WARNING) and names itself: the autopilot keeps its pitot
    sev, text = event_text(Event(10.0, "pitot_fault", "detected", "lift",
                                 {"residual_mps": -2.04, "held_s": 0.1,
                                  "synthetic_mps": 21.4}, "suspect"), None)
    assert (sev, text) == (4, "PITOT SUSPECT lift -2.0m/s 0.1s, synth 21.4")
    sev, text = event_text(Event(20.0, "gnss_fault", "detected", "frozen",
                                 {"velocity_ned_mps": [1, 2, 3]}), None)
    assert (sev, text) == (4, "GNSS FAULT frozen: excluded, synth degraded")
    # every text fits one STATUSTEXT (char[50]), whatever the criterion and values
    for kind in ("pitot_fault", "gnss_fault", "accel_fault"):
        for state in ("detected", "cleared"):
            ev = Event(1.0, kind, state, "derivative_and_more", {
                "residual_mps": -123.456, "held_s": 12345.6, "synthetic_mps": 123.4,
                "fault_duration_s": 12345.6, "healthy_for_s": 1234.5})
            assert len(event_text(ev, None)[1]) <= 50
    sev, text = event_text(Event(26.0, "gnss_fault", "cleared", "recovered",
                                 {"healthy_for_s": 3.0}), None, fault_s=6.0)
    assert sev == 5 and text.startswith("GNSS OK again after 6.0 s")


@pytest.mark.concurrent
def test_a_suspect_never_delays_the_failure_that_follows():
    """A suspect's STATUSTEXTs have their own rate budget: the CRITICAL that confirms it
    0.4 s later goes out at once (one key would hold it for the limiter's 1 s)."""
    from synthair_companion.monitors.events import Event

    d = Daemon(load_profile("kinematic"), _config())
    sent: list[tuple[int, str]] = []
    d.fanout._send_statustext = lambda sev, text: sent.append((sev, text))
    d.fanout.event(Event(10.0, "pitot_fault", "detected", "lift", {"residual_mps": -2.0},
                         "suspect"), None, None)
    d.fanout.event(Event(10.4, "pitot_fault", "detected", "lift", {"residual_mps": -3.5},
                         "failed"), None, None)
    assert [(sev, text.split(" ")[1]) for sev, text in sent] == [(4, "SUSPECT"), (2, "FAIL")]


@pytest.mark.concurrent
def test_other_systems_are_ignored_unless_configured():
    from synthair_companion.links import Received
    from synthair_companion.mavlink.dialect import mavlink

    d = Daemon(load_profile("kinematic"), _config(mavlink={"system_id": 1}))
    link = d._links[0]

    def rx(sysid: int, msg) -> Received:
        mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        raw = msg.pack(mav)
        return Received(100.0, mav.decode(bytearray(raw)), raw, link, ("127.0.0.1", 1))

    hb = mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)  # fixed wing, ArduPilot
    gcs = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)  # a GCS
    att = mavlink.MAVLink_attitude_message(1000, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0)
    d._on_message(rx(7, hb))
    d._on_message(rx(7, att))
    d._on_message(rx(1, gcs))
    assert d.autopilot is None and "attitude" not in d.inputs
    d._on_message(rx(1, hb))
    for _ in range(CONFIRM_FRAMES - 2):  # the run that confirms its HEARTBEAT
        d._on_message(rx(1, gcs))
    assert d.autopilot is None
    d._on_message(rx(7, att))  # another system's frame is not part of the run
    assert d.autopilot is None
    d._on_message(rx(1, gcs))
    assert d.autopilot is not None and d.autopilot.system_id == 1
    d._on_message(rx(7, att))
    assert "attitude" not in d.inputs and d.session.counters["other_system"] == 1
    d._on_message(rx(1, att))
    assert "attitude" in d.inputs and d.counters["handler_errors"] == 0


def test_a_wildcard_bind_is_warned_at_start_and_loopback_is_the_default():
    assert ServiceConfig().mavlink.links == ["udpin:127.0.0.1:14550"]

    async def main(links):
        d = Daemon(load_profile("kinematic"), _config(mavlink={"links": links}))
        await d.start()
        await d.close()
        return [t for _, t in d.notices if "every interface" in t]

    [warned] = asyncio.run(asyncio.wait_for(main(["udpin:0.0.0.0:0"]), 20))
    assert "0.0.0.0" in warned and "any host on the network" in warned
    assert asyncio.run(asyncio.wait_for(main(["udpin:127.0.0.1:0"]), 20)) == []


def test_record_and_events_append_across_restarts(tmp_path, faulty_log):
    from synthair_companion.outputs.csv_writer import COLUMNS
    from synthair_companion.service.daemon import open_events, open_record

    rec, evp = tmp_path / "r.csv", tmp_path / "e.jsonl"
    evp.write_text('{"earlier": "run"}\n')
    rows = []
    for _ in range(2):  # the service, then the service restarted
        record, events = open_record(rec), open_events(evp)
        d = Daemon(load_profile("kinematic"), _config(), record=record, events_out=events)
        asyncio.run(asyncio.wait_for(_serve(d, faulty_log, 3.0), 20))
        record.close()
        events.close()
        rows.append(d.counters["steps"])
    lines = rec.read_text().splitlines()
    assert rows[0] > 0 and rows[1] > 0
    assert lines[0] == ",".join(COLUMNS) and lines.count(lines[0]) == 1  # one header
    assert len(lines) == 1 + sum(rows)  # every step of both runs
    assert evp.read_text().startswith('{"earlier": "run"}\n')
    # a record of other columns (another version's) is kept aside, not appended to
    rec.write_text("a,b\n1,2\n")
    open_record(rec).close()
    assert (tmp_path / "r.csv.1").read_text() == "a,b\n1,2\n" and rec.read_text() == ""


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_a_full_disk_is_reported_once_and_the_service_keeps_flying(faulty_log, caplog):
    from synthair_companion.service.daemon import open_events, open_record

    record, events = open_record(Path("/dev/full")), open_events(Path("/dev/full"))
    d = Daemon(load_profile("kinematic"), _config(), record=record, events_out=events)
    with caplog.at_level("ERROR", logger="synthair_companion"):
        src = asyncio.run(asyncio.wait_for(_serve(d, faulty_log, 4.0), 20))
    record.close()
    events.close()
    assert d.counters["steps"] > 0 and d.counters["handler_errors"] == 0
    assert len(src.of_type("AIRSPEED")) > 10  # flying on
    full = [r for r in caplog.records if "No space left on device" in r.getMessage()]
    assert 1 <= len(full) <= 4  # once per file, and once more each if closed unwritten
    h = d.health()["files"]
    assert h["record"]["error"] == "No space left on device"
    assert h["record"]["write_errors"] > 1
