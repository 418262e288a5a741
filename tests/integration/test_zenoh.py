"""Zenoh republishing (issue 6) with real zenoh sessions on loopback.

A second session in the test subscribes (peer mode connecting to the publisher's
listen endpoint, and through a session opened in router mode as a stand-in for
zenohd). Every port is ephemeral on 127.0.0.1; multicast and gossip scouting are off.
"""

from __future__ import annotations

import json
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh
from conftest import ALFA
from pydantic import ValidationError

from synthair_companion.faults import parse_fault, rewrite_tlog
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.outputs.payloads import (
    PAYLOADS,
    AirdataPayload,
    EventPayload,
    HealthPayload,
    StatePayload,
    airdata_from_result,
    event_payload,
)
from synthair_companion.outputs.zenoh_pub import HealthTicker, ZenohPublisher, ZenohUnavailable
from synthair_companion.settings.profile import load_profile
from synthair_companion.settings.zenoh import ZenohSection

ROOT = Path(__file__).resolve().parents[2]
LOG = str(ALFA)
VID = "42"
#: Bound on waiting for declarations to propagate [s] (they take 100-200 ms).
READY_S = 5.0


# ---------------------------------------------------------------------- helpers
def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def open_session(mode: str, listen=(), connect=(), gossip: bool = False) -> zenoh.Session:
    conf = {
        "mode": mode,
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": gossip}},
    }
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


def wait_until(cond, timeout: float = READY_S, what: str = "condition") -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.005)


def wait_matching(pub: ZenohPublisher, topics=("airdata", "events", "health")) -> None:
    """Bounded wait until the subscriber's declaration reached each publisher."""
    for t in topics:
        wait_until(lambda t=t: pub.matching(t), what=f"matching {t}")


class Recorder:
    """Subscriber callback that keeps (key, encoding, decoded JSON, wall time)."""

    def __init__(self, block_s: float = 0.0):
        self.samples: list[tuple[str, zenoh.Encoding, dict, float]] = []
        self.block_s = block_s
        self.release = threading.Event()
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        item = (str(sample.key_expr), sample.encoding, json.loads(sample.payload.to_bytes()),
                time.monotonic())
        with self.lock:
            self.samples.append(item)
        if self.block_s:
            self.release.wait(self.block_s)

    def of(self, topic: str) -> list[dict]:
        with self.lock:
            return [d for k, _, d, _ in self.samples if k.endswith("/" + topic)]

    def times(self, topic: str) -> list[float]:
        with self.lock:
            return [t for k, _, _, t in self.samples if k.endswith("/" + topic)]


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A replayed flight with an injected pitot drop at 30 s: results and events/step."""
    dst = tmp_path_factory.mktemp("zenoh") / "pitot_drop.tlog"
    rewrite_tlog(LOG, dst, [parse_fault("pitot-drop@30")])
    prof = load_profile("kinematic")
    mp = MonitoredPipeline(prof)
    events: list[list] = []

    def on_result(_res):
        events.append(mp.pop_events())

    run = process_tlog(dst, prof, end_s=40, pipeline=mp, on_result=on_result)
    assert len(run.results) == len(events) > 300
    assert any(e.kind == "pitot_fault" and e.state == "detected" for ev in events for e in ev)
    return run.results, events


def replay(pub: ZenohPublisher, flight, speed: float):
    """Feed the publisher as the daemon would, at ``speed`` x the log's rate; returns
    the caller-side time of each publish_airdata [s] and the payloads it accepted."""
    results, events = flight
    cost, accepted = [], []
    t0_log, t0 = results[0].t_s, time.monotonic()
    for res, evs in zip(results, events, strict=True):
        due = t0 + (res.t_s - t0_log) / speed
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        payload = airdata_from_result(res, VID)
        c = time.perf_counter()
        ok = pub.publish_airdata(payload)
        cost.append(time.perf_counter() - c)
        if ok:
            accepted.append(payload)
        for ev in evs:
            pub.publish_event(event_payload(ev, VID))
    return cost, accepted


def check_flight(rec: Recorder, pub: ZenohPublisher, flight, expected_airdata) -> None:
    """Every sample published arrived, JSON-encoded and valid; events arrived."""
    results, events = flight
    wait_until(lambda: len(rec.of("airdata")) >= pub.stats()["published"]["airdata"]
               and pub.stats()["published"]["airdata"] == len(expected_airdata),
               what="all airdata samples")
    got = rec.of("airdata")
    assert got == [json.loads(p.model_dump_json()) for p in expected_airdata]
    for d in got:
        AirdataPayload.model_validate(d)
    assert all(enc == zenoh.Encoding.APPLICATION_JSON for _, enc, _, _ in rec.samples)
    want_ev = [event_payload(e, VID).model_dump(mode="json") for ev in events for e in ev]
    wait_until(lambda: len(rec.of("events")) == len(want_ev), what="events")
    assert rec.of("events") == want_ev
    detected = [d for d in rec.of("events") if d["state"] == "detected"]
    assert detected and detected[0]["kind"] == "pitot_fault"
    assert detected[0]["t_s"] > results[0].t_s + 29.0  # injected at 30 s into the log
    # after the detection the airdata payloads carry the fault flag
    after = [d for d in got if d["t_s"] > detected[0]["t_s"] + 0.5]
    assert after and all(d["faults"]["pitot_fault"] == 1 for d in after)
    st = pub.stats()
    assert st["dropped"] == {"events": 0, "health": 0, "airdata": 0}
    assert st["errors"] == 0


def health_fn_factory(pub: ZenohPublisher, state: dict):
    def health():
        state["n"] = state.get("n", 0) + 1
        return {
            "inputs": {"imu": {"age_s": 0.01, "rate_hz": 10.0}},
            "links": {"fc": {"state": "up", "counters": {"rx": state["n"]}}},
            "counters": {"ticks": state["n"]},
            "estimator": {"running": True, "converged": True, "steps": state["n"]},
        }
    return health


def check_health(rec: Recorder, n_min: int) -> None:
    wait_until(lambda: len(rec.of("health")) >= n_min, what="health")
    hs = rec.of("health")
    for h in hs:
        p = HealthPayload.model_validate(h)
        assert p.vehicle_id == VID and p.zenoh is not None and p.estimator.running
    ts = rec.times("health")
    gaps = [b - a for a, b in zip(ts, ts[1:], strict=False)]
    assert gaps and all(0.8 < g < 1.2 for g in gaps), gaps  # 1 Hz
    # the zenoh stats inside health count what had been published
    assert hs[-1]["zenoh"]["published"]["airdata"] > hs[0]["zenoh"]["published"]["airdata"]


def check_state(session: zenoh.Session, pub: ZenohPublisher, last_airdata) -> None:
    replies = list(session.get(f"synthair/{VID}/state", timeout=READY_S))
    assert len(replies) == 1 and replies[0].ok is not None, replies
    sample = replies[0].ok
    assert sample.encoding == zenoh.Encoding.APPLICATION_JSON
    st = StatePayload.model_validate_json(sample.payload.to_bytes())
    assert st.vehicle_id == VID
    assert st.airdata == last_airdata
    assert st.health is not None and st.health.estimator.running
    assert pub.stats()["queries_answered"] >= 1


def check_liveliness_goes(session: zenoh.Session, pub: ZenohPublisher) -> None:
    changes: list[zenoh.SampleKind] = []
    sub = session.liveliness().declare_subscriber(
        f"synthair/{VID}/alive", lambda s: changes.append(s.kind), history=True)
    try:
        wait_until(lambda: zenoh.SampleKind.PUT in changes, what="liveliness token")
        # a query routed through a router may reach it before the token's declaration
        # has (the subscriber above can hear the token first): asked again until it is
        # there, and then exactly once
        alive: list = []

        def answered() -> bool:
            alive[:] = list(session.liveliness().get(f"synthair/{VID}/alive", timeout=1.0))
            return bool(alive)

        wait_until(answered, what="liveliness token in a query")
        assert len(alive) == 1 and alive[0].ok is not None
        pub.close()
        wait_until(lambda: zenoh.SampleKind.DELETE in changes, what="token removal")
        alive = list(session.liveliness().get(f"synthair/{VID}/alive", timeout=1.0))
        assert [r for r in alive if r.ok is not None] == []
    finally:
        sub.undeclare()


# ---------------------------------------------------------------------- settings
@pytest.mark.concurrent
def test_settings_defaults_are_loopback_only():
    cfg = ZenohSection()
    zc = cfg.zenoh_config()
    assert zc["mode"] == "peer"
    assert zc["listen"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    assert zc["connect"]["endpoints"] == []
    assert zc["scouting"] == {"multicast": {"enabled": False}, "gossip": {"enabled": False}}
    assert cfg.key_prefix("7") == "synthair/7"
    assert ZenohSection(prefix="fleet/a").key_prefix("7") == "fleet/a"
    # a real zenoh accepts it
    zenoh.Config.from_json5(json.dumps(zc))


@pytest.mark.concurrent
@pytest.mark.parametrize("kw, field", [
    ({"listen": ["127.0.0.1:7447"]}, "listen"),
    ({"connect": ["tcp/127.0.0.1"]}, "connect"),
    ({"connect": ["tcp/127.0.0.1:70000"]}, "connect"),
    ({"listen": ["foo/127.0.0.1:1"]}, "listen"),
    ({"prefix": "synthair/*"}, "prefix"),
    ({"mode": "client"}, "connect"),
    ({"mode": "bridge"}, "mode"),
    ({"username": "u"}, "password_file"),
    ({"queue_size": 0}, "queue_size"),
    ({"airdata_hz": 0}, "airdata_hz"),
    ({"bogus": 1}, "bogus"),
])
def test_settings_errors_name_the_field(kw, field):
    with pytest.raises(ValidationError) as exc:
        ZenohSection(**kw)
    assert field in str(exc.value)


@pytest.mark.concurrent
def test_settings_tls_auth_and_extra_pass_through(tmp_path):
    pw = tmp_path / "pw"
    pw.write_text("s3cret\n")
    cfg = ZenohSection(
        mode="client", connect=["tls/[::1]:7447"], listen=["tcp/127.0.0.1:1"],
        tls_root_ca_certificate=tmp_path / "ca.pem",
        tls_connect_certificate=tmp_path / "c.pem", tls_connect_private_key=tmp_path / "c.key",
        username="uav", password_file=pw,
        extra_json5={"transport": {"link": {"tls": {"verify_name_on_connect": False}}}},
    )
    zc = cfg.zenoh_config()
    assert zc["listen"]["endpoints"] == []  # a client does not listen
    tls = zc["transport"]["link"]["tls"]
    assert tls["root_ca_certificate"] == str(tmp_path / "ca.pem")
    assert tls["connect_private_key"] == str(tmp_path / "c.key")
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is False
    assert zc["transport"]["auth"]["usrpwd"] == {"user": "uav", "password": "s3cret"}
    zenoh.Config.from_json5(json.dumps(zc))


@pytest.mark.concurrent
def test_modules_import_without_zenoh():
    code = (
        "import sys; sys.modules['zenoh'] = None\n"
        "import synthair_companion.outputs.payloads, synthair_companion.settings.zenoh\n"
        "from synthair_companion.outputs.zenoh_pub import ZenohPublisher, ZenohUnavailable\n"
        "from synthair_companion.settings.zenoh import ZenohSection\n"
        "p = ZenohPublisher(ZenohSection(), '1')\n"
        "p.publish_airdata({'t_s': 1.0})  # not started: a no-op\n"
        "ZenohPublisher(ZenohSection(enabled=False), '1').start()  # disabled: fine\n"
        "try:\n    p.start()\nexcept ZenohUnavailable as e:\n    print('unavailable:', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "unavailable: eclipse-zenoh is not installed" in out.stdout
    code2 = ("import sys, synthair_companion.outputs.payloads, "
             "synthair_companion.settings.zenoh, synthair_companion.outputs.zenoh_pub, "
             "synthair_companion.commands.schema; print('zenoh' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code2], capture_output=True, text=True,
                         cwd=ROOT, timeout=60)
    assert out.stdout.strip() == "False", out.stderr


@pytest.mark.concurrent
def test_schema_command(tmp_path, capsys):
    from synthair_companion.cli import main

    assert main(["schema"]) == 0
    schemas = json.loads(capsys.readouterr().out)
    assert set(schemas) == set(PAYLOADS) == {"airdata", "events", "health", "state"}
    for sch in schemas.values():
        assert {"version", "vehicle_id", "t_s"} <= set(sch["properties"])
    assert schemas["airdata"]["properties"]["wind_ned_mps"]["minItems"] == 3
    assert main(["schema", "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "airdata.schema.json", "events.schema.json", "health.schema.json", "state.schema.json"]


def test_payload_helpers(flight):
    results, events = flight
    res = next(r for r in results if r.pitot_tas_mps is not None)
    p = airdata_from_result(res, VID)
    assert p.version == 1 and p.vehicle_id == VID and p.t_s == res.t_s
    assert p.pitot_residual_mps == pytest.approx(res.pitot_tas_mps - res.airspeed_mps)
    assert p.wind_ned_mps == list(res.wind_ned_mps) and p.used == list(res.used)
    assert AirdataPayload.model_validate_json(p.model_dump_json()) == p
    ev = next(e for evs in events for e in evs)
    e = event_payload(ev, VID)
    assert isinstance(e, EventPayload)
    assert e.model_dump(exclude={"version", "vehicle_id"}) == ev.to_dict()
    # the stage travels; a reader's payload without one is failed (design.md)
    from synthair_companion.monitors.events import Event

    sus = event_payload(Event(1.0, "pitot_fault", "detected", "lift", {}, "suspect"), VID)
    assert EventPayload.model_validate_json(sus.model_dump_json()).stage == "suspect"
    old = {k: v for k, v in e.model_dump(mode="json").items() if k != "stage"}
    assert EventPayload.model_validate(old).stage == "failed"


# ---------------------------------------------------------------------- sessions
def test_peer_replay_events_health_state_liveliness(flight):
    """Peer subscriber connected to the publisher's listen endpoint, every step."""
    port = free_port()
    cfg = ZenohSection(listen=[f"tcp/127.0.0.1:{port}"], health_hz=1.0)
    pub = ZenohPublisher(cfg, VID)
    pub.start()
    sub_s = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
    rec = Recorder()
    sub = sub_s.declare_subscriber(f"synthair/{VID}/**", rec)
    try:
        wait_matching(pub)
        ticker = HealthTicker(pub, health_fn_factory(pub, {})).start()
        cost, accepted = replay(pub, flight, speed=12.0)  # 40 s of log in ~3.3 s
        ticker.stop()
        expected = [airdata_from_result(r, VID) for r in flight[0]]
        assert accepted == expected  # airdata_hz None: every output step
        check_flight(rec, pub, flight, expected)
        check_health(rec, n_min=3)
        # a publish hands the sample to the background thread, never waits on the
        # network (a send costs milliseconds); its microseconds are bench_zenoh.py's
        assert statistics.median(cost) < 1e-3
        check_state(sub_s, pub, expected[-1])
        check_liveliness_goes(sub_s, pub)
    finally:
        pub.close()
        sub.undeclare()
        sub_s.close()


@pytest.mark.parametrize("pub_mode, sub_mode, gossip", [
    ("client", "client", False), ("peer", "client", False), ("client", "peer", False),
    ("peer", "peer", True),
])
def test_router_replay_at_configured_rate(flight, pub_mode, sub_mode, gossip):
    """Publisher and subscriber both connect to a session opened in router mode (the
    stand-in for zenohd), as clients or as peers. Two peers behind a router need gossip
    scouting and a (loopback, ephemeral) listen endpoint each: the router introduces
    them and they connect directly; without gossip they never match."""
    rport = free_port()
    ep = f"tcp/127.0.0.1:{rport}"
    router = open_session("router", listen=[ep], gossip=gossip)
    own = ["tcp/127.0.0.1:0"] if gossip else []
    cfg = ZenohSection(mode=pub_mode, listen=own, connect=[ep], airdata_hz=5.0,
                       gossip_scouting=gossip)
    pub = ZenohPublisher(cfg, VID)
    sub_s = open_session(sub_mode, listen=own, connect=[ep], gossip=gossip)
    rec = Recorder()
    sub = sub_s.declare_subscriber(f"synthair/{VID}/**", rec)
    try:
        pub.start()
        wait_matching(pub)
        ticker = HealthTicker(pub, health_fn_factory(pub, {})).start()
        _, expected = replay(pub, flight, speed=12.0)
        ticker.stop()
        # the decimation is on the log time base: 5 Hz over the flight's span
        span = flight[0][-1].t_s - flight[0][0].t_s
        assert abs(len(expected) - span * 5.0) <= 2
        check_flight(rec, pub, flight, expected)
        assert pub.stats()["decimated"] == len(flight[0]) - len(expected)
        ts = [d["t_s"] for d in rec.of("airdata")]
        assert statistics.mean(b - a for a, b in zip(ts, ts[1:], strict=False)) == (
            pytest.approx(0.2, rel=0.02))
        check_health(rec, n_min=3)
        check_state(sub_s, pub, airdata_from_result(flight[0][-1], VID))
        check_liveliness_goes(sub_s, pub)
    finally:
        pub.close()
        sub.undeclare()
        sub_s.close()
        router.close()


def test_blocking_subscriber_does_not_stall_publisher(flight):
    """A subscriber that sleeps in its callback: publish_airdata never waits for it, the
    publisher drops and counts instead of blocking, and keeps publishing."""
    port = free_port()
    cfg = ZenohSection(listen=[f"tcp/127.0.0.1:{port}"], queue_size=64)
    pub = ZenohPublisher(cfg, VID)
    pub.start()
    assert not pub.matching("airdata")  # nobody subscribed yet
    sub_s = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
    rec = Recorder(block_s=0.2)
    sub = sub_s.declare_subscriber(f"synthair/{VID}/airdata", rec)
    payloads = [airdata_from_result(r, VID) for r in flight[0]]
    try:
        wait_matching(pub, ("airdata",))
        n = 5000
        cost = []
        t_all = time.perf_counter()
        for i in range(n):
            p = payloads[i % len(payloads)]
            c = time.perf_counter()
            pub.publish_airdata(p)
            cost.append(time.perf_counter() - c)
        t_all = time.perf_counter() - t_all
        # no publish waits for the subscriber's 0.2 s callback, nor do all of them
        # together (blocking, they would take 5000 x 0.2 s); what a publish costs in
        # microseconds is benchmarks/bench_zenoh.py's to measure, not a test's
        assert max(cost) < 0.1, max(cost)
        assert t_all < 2.0, t_all
        # a burst faster than the background thread: the oldest are dropped and counted
        wait_until(lambda: not pub._queues["airdata"], what="queue drained")
        st = pub.stats()
        assert st["dropped"]["airdata"] > 0
        assert st["published"]["airdata"] + st["dropped"]["airdata"] == n
        # then at 100 Hz for 1 s: the background thread is not stuck on the slow
        # subscriber (zenoh drops under congestion), every sample is put
        before = st["published"]["airdata"]
        slow = []
        for i in range(100):
            c = time.perf_counter()
            pub.publish_airdata(payloads[i])
            slow.append(time.perf_counter() - c)
            time.sleep(0.01)
        wait_until(lambda: pub.stats()["published"]["airdata"] == before + 100,
                   timeout=2.0, what="paced samples put")
        assert max(slow) < 0.1, max(slow)  # never the subscriber's 0.2 s callback
        assert pub.stats()["dropped"]["airdata"] == st["dropped"]["airdata"]
        assert len(rec.of("airdata")) < n  # the subscriber really was slow
    finally:
        rec.release.set()
        rec.block_s = 0.0
        pub.close()
        sub.undeclare()
        sub_s.close()


@pytest.mark.concurrent
def test_start_errors_and_idempotent_close():
    port = free_port()
    a = ZenohPublisher(ZenohSection(listen=[f"tcp/127.0.0.1:{port}"]), VID)
    a.start()
    try:
        b = ZenohPublisher(ZenohSection(listen=[f"tcp/127.0.0.1:{port}"]), "43")
        with pytest.raises(ZenohUnavailable, match=f"tcp/127.0.0.1:{port}"):
            b.start()  # the port is taken
        assert not b.started
    finally:
        a.close()
    a.close()  # twice: harmless
    a.publish_airdata(airdata_payload_stub())  # after close: a no-op
    assert a.stats()["published"]["airdata"] == 0


def airdata_payload_stub() -> AirdataPayload:
    return AirdataPayload(vehicle_id=VID, t_s=1.0, airspeed_mps=15.0, airspeed_sigma_mps=0.2,
                          wind_ned_mps=[0, 0, 0], wind_var=[1, 1, 1], alpha_deg=0.0,
                          beta_deg=0.0, valid=True, converging=False)


def test_listen_tool_records_csv(flight, tmp_path):
    """tools/zenoh_listen.py, the users' example: a CSV of airdata and printed lines."""
    port = free_port()
    cfg = ZenohSection(listen=[f"tcp/127.0.0.1:{port}"])
    pub = ZenohPublisher(cfg, VID)
    pub.start()
    csv_path = tmp_path / "air.csv"
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "tools" / "zenoh_listen.py"), "--connect",
         f"tcp/127.0.0.1:{port}", "--prefix", f"synthair/{VID}", "--csv", str(csv_path),
         "--duration", "20", "--until-gone"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        wait_until(lambda: pub.matching("airdata"), timeout=15.0,
                   what="listener subscribed")
        payloads = [airdata_from_result(r, VID) for r in flight[0][:50]]
        for p in payloads:
            pub.publish_airdata(p)
            time.sleep(0.002)
        pub.publish_event(event_payload(next(e for evs in flight[1] for e in evs), VID))
        wait_until(lambda: pub.stats()["published"]["events"] == 1, what="event put")
        time.sleep(0.3)
    finally:
        pub.close()  # the listener exits when the liveliness token goes (--duration bound)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    lines = csv_path.read_text().splitlines()
    assert lines[0].startswith("recv_time_s,key,t_s,airspeed_mps,airspeed_sigma_mps")
    assert len(lines) == 1 + len(payloads)
    assert "pitot_fault detected" in out
