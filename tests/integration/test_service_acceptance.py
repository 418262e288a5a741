"""Service acceptance checks of issues 6 and 7 that run the daemon as users do.

- issue 7: ``synthair run`` started from the example ArduPilot SITL config with
  NOTIFY_SOCKET at a test socket sends READY=1, periodic WATCHDOG=1, and STOPPING=1
  on SIGTERM (a real subprocess, a real AF_UNIX datagram socket);
- issue 6: a Zenoh subscriber that blocks in its callback does not slow the daemon's
  MAVLink output: AIRSPEED keeps its rate and its datagram-in to AIRSPEED-out latency.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

from conftest import ALFA
from conftest import SITL_QUADPLANE as SITL

from synthair_companion.commands.replay import replay
from synthair_companion.links import open_link
from synthair_companion.service.daemon import Daemon
from synthair_companion.settings.profile import load_profile
from synthair_companion.settings.service import ServiceConfig

ROOT = Path(__file__).resolve().parents[2]


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_daemon_from_the_sitl_example_config_notifies_systemd(tmp_path):
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.1)
    port = _free_udp_port()
    env = dict(os.environ, NOTIFY_SOCKET=path, WATCHDOG_USEC="1000000",
               SYNTHAIR_ZENOH__ENABLED="false")
    env.pop("WATCHDOG_PID", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "synthair_companion", "run", "--config",
         str(ROOT / "config" / "ardupilot-quadplane-sitl.toml"),
         "--mavlink", f"udpin:127.0.0.1:{port}"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    msgs: list[tuple[float, str]] = []

    def drain(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                msgs.append((time.monotonic(), sock.recv(4096).decode()))
            except TimeoutError:
                pass

    try:
        drain(2.0)  # the daemon is up but no autopilot yet: not READY
        assert not any(m.startswith("READY=1") for _, m in msgs)

        async def feed():
            link = open_link(f"udpout:127.0.0.1:{port}")
            await link.start()
            try:
                await replay(SITL, speed=4.0, start_s=60.0, end_s=84.0, link=link)
            finally:
                await link.close()

        import threading

        t = threading.Thread(target=lambda: asyncio.run(feed()))
        t.start()
        drain(5.0)
        proc.send_signal(signal.SIGTERM)
        drain(2.0)
        t.join(timeout=10)
        rc = proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        sock.close()
    err = proc.stderr.read().decode(errors="replace")
    kinds = [m.split("\n")[0] for _, m in msgs]
    assert rc == 0, err[-2000:]
    assert sum(k.startswith("READY=1") for k in kinds) == 1, kinds
    ready_t = next(t for t, m in msgs if m.startswith("READY=1"))
    pings = [t for t, m in msgs if m.startswith("WATCHDOG=1") and t > ready_t]
    assert len(pings) >= 5, kinds  # half the 1 s watchdog interval, over ~5 s
    gaps = [b - a for a, b in zip(pings, pings[1:], strict=False)]
    assert max(gaps) < 1.0
    assert kinds[-1].startswith("STOPPING=1")


def test_blocking_zenoh_subscriber_does_not_slow_mavlink_output():
    import zenoh

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    zport = s.getsockname()[1]
    s.close()
    cfg = ServiceConfig.model_validate({
        "mavlink": {"links": ["udpin:127.0.0.1:0"]}, "vehicle_id": "slowsub",
        "zenoh": {"enabled": True, "listen": [f"tcp/127.0.0.1:{zport}"]}})
    conf = zenoh.Config.from_json5(json.dumps({
        "mode": "peer", "connect": {"endpoints": [f"tcp/127.0.0.1:{zport}"]},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
    got = []

    def slow(sample) -> None:
        got.append(time.monotonic())
        time.sleep(0.25)  # a consumer that blocks in its callback

    results = {}

    async def main():
        d = Daemon(load_profile("kinematic"), cfg)
        trace = d.enable_trace()
        await d.start()
        session = zenoh.open(conf)
        sub = session.declare_subscriber("synthair/slowsub/airdata", slow)
        await asyncio.sleep(0.5)
        link = open_link(f"udpout:127.0.0.1:{d._links[0].local_address[1]}",
                         clock=time.monotonic)
        airspeed: list[float] = []
        link.add_listener(lambda rx: airspeed.append(rx.rx_time_s)
                          if rx.msg.get_type() == "AIRSPEED" else None)
        await link.start()
        try:
            await replay(ALFA, speed=4.0, start_s=30.0, end_s=70.0, link=link)
            await asyncio.sleep(0.3)
        finally:
            await link.close()
            await d.close()
            sub.undeclare()
            session.close()
        results.update(airspeed=airspeed, trace=trace, daemon=d)

    asyncio.run(asyncio.wait_for(main(), 40))
    air = results["airspeed"]
    span = air[-1] - air[0]
    # 10 Hz of log time at 4x = 40 per wall second
    assert len(air) / span > 0.9 * 40.0, (len(air), span)
    tr = results["trace"]
    lat = [(b - a) * 1e-9 for a, b in zip(tr.datagram_ns, tr.sent_ns, strict=False)]
    assert statistics.median(lat) < 0.005 and sorted(lat)[int(0.99 * len(lat))] < 0.02
    # the subscriber was blocked most of the time, so it saw far fewer samples
    assert 0 < len(got) < len(air) / 2
    # and the daemon still put every airdata sample: what the slow subscriber missed
    # was lost on its side (zenoh's congestion control drops), not in our pipeline
    z = results["daemon"].zenoh.stats()
    assert z["published"]["airdata"] >= 0.9 * len(air)


def test_zenoh_vehicle_id_defaults_to_the_autopilot_system_id():
    import zenoh

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    zport = s.getsockname()[1]
    s.close()
    cfg = ServiceConfig.model_validate({
        "mavlink": {"links": ["udpin:127.0.0.1:0"]},
        "zenoh": {"enabled": True, "listen": [f"tcp/127.0.0.1:{zport}"]}})
    keys: set[str] = set()

    async def main():
        d = Daemon(load_profile("kinematic"), cfg)
        await d.start()
        assert d.vehicle_id is None and d.zenoh is None  # not known before a heartbeat
        link = open_link(f"udpout:127.0.0.1:{d._links[0].local_address[1]}")
        await link.start()
        session = None
        try:
            await replay(ALFA, speed=8.0, start_s=30.0, end_s=34.0, link=link)
            assert d.vehicle_id == "sysid1" and d.zenoh is not None
            conf = zenoh.Config.from_json5(json.dumps({
                "mode": "peer", "connect": {"endpoints": [f"tcp/127.0.0.1:{zport}"]},
                "listen": {"endpoints": []},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
            session = zenoh.open(conf)
            sub = session.declare_subscriber("synthair/**", lambda smp: keys.add(str(smp.key_expr)))
            await asyncio.sleep(0.5)
            await replay(ALFA, speed=8.0, start_s=34.0, end_s=40.0, link=link)
            sub.undeclare()
        finally:
            await link.close()
            await d.close()
            if session is not None:
                session.close()

    asyncio.run(asyncio.wait_for(main(), 30))
    assert "synthair/sysid1/airdata" in keys
