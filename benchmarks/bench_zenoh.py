#!/usr/bin/env python3
"""Zenoh publish-to-receive latency on loopback (issue 6, for the README).

For each topology (``peer``: the subscriber connects to the publisher's listen endpoint;
``router``: both are clients of a session opened in router mode, the stand-in for
zenohd) and each subscriber placement (another process, or the same process), it
publishes N airdata payloads at a fixed rate and prints p50/p99/max of:

- ``ZenohPublisher``: from the ``publish_airdata`` call (caller thread) to the
  subscriber's callback, i.e. including the bounded queue, the background thread and
  the pydantic JSON serialisation;
- ``raw put``: ``Publisher.put`` of the same JSON bytes to the callback (the floor);
- the caller-side cost of ``publish_airdata``.

Both ends read CLOCK_MONOTONIC (``time.monotonic_ns``), shared by all processes.

    .venv/bin/python benchmarks/bench_zenoh.py [--n 1000] [--rate 200]
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

KEY_PREFIX = "bench/1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def open_session(mode: str, listen=(), connect=()):
    import zenoh

    conf = {"mode": mode, "listen": {"endpoints": list(listen)},
            "connect": {"endpoints": list(connect)},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


class Receiver:
    """Records the receive time of each sequence number (t_s of the payload)."""

    def __init__(self):
        self.recv: dict[int, int] = {}
        self.lock = threading.Lock()

    def __call__(self, sample) -> None:
        now = time.monotonic_ns()
        seq = int(json.loads(sample.payload.to_bytes())["t_s"])
        with self.lock:
            self.recv[seq] = now


def run_subscriber(args) -> int:
    """--role sub: subscribe, print READY, then the receive times as JSON at the end."""
    s = open_session(args.mode, connect=[args.connect])
    rec = Receiver()
    sub = s.declare_subscriber(f"{KEY_PREFIX}/**", rec)
    print("READY", flush=True)
    end = time.monotonic() + args.timeout
    while time.monotonic() < end:
        line = sys.stdin.readline()
        if not line or line.strip() == "DONE":
            break
    time.sleep(0.2)
    with rec.lock:
        out = dict(rec.recv)
    print(json.dumps(out), flush=True)
    sub.undeclare()
    s.close()
    return 0


def payload(seq: int):
    from synthair_companion.outputs.payloads import AirdataPayload

    return AirdataPayload(
        vehicle_id="1", t_s=float(seq), airspeed_mps=17.3, airspeed_sigma_mps=0.21,
        pitot_tas_mps=17.1, pitot_residual_mps=-0.2, wind_ned_mps=[-1.5, 0.48, 1.09],
        wind_var=[0.0059, 0.0094, 0.018], alpha_deg=-2.2, beta_deg=1.9, valid=True,
        converging=False, used=["gnss_n", "gnss_e", "gnss_d", "sideslip"],
        faults={"pitot_fault": 0, "gnss_fault": 0, "accel_fault": 0, "rpm_fault": 0},
    )


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def one_run(topology: str, placement: str, n: int, rate: float) -> list[tuple]:
    import zenoh

    from synthair_companion.outputs.zenoh_pub import ZenohPublisher
    from synthair_companion.settings.zenoh import ZenohSection

    router = None
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    if topology == "router":
        router = open_session("router", listen=[ep])
        cfg = ZenohSection(mode="client", connect=[ep], prefix=KEY_PREFIX)
        sub_mode = "client"
    else:
        cfg = ZenohSection(listen=[ep], prefix=KEY_PREFIX)
        sub_mode = "peer"
    pub = ZenohPublisher(cfg, "1")
    pub.start()
    raw = pub._session.declare_publisher(f"{KEY_PREFIX}/raw",
                                         encoding=zenoh.Encoding.APPLICATION_JSON)
    proc = sub_s = sub = rec = None
    if placement == "process":
        proc = subprocess.Popen(
            [sys.executable, __file__, "--role", "sub", "--mode", sub_mode, "--connect", ep],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "READY"
    else:
        sub_s = open_session(sub_mode, connect=[ep])
        rec = Receiver()
        sub = sub_s.declare_subscriber(f"{KEY_PREFIX}/**", rec)
    end = time.monotonic() + 10.0
    while not (pub.matching("airdata") and raw.matching_status.matching):
        if time.monotonic() > end:
            raise RuntimeError("subscriber never matched")
        time.sleep(0.005)
    time.sleep(0.2)

    sent_pub: dict[int, int] = {}
    sent_raw: dict[int, int] = {}
    cost: list[float] = []
    period = 1.0 / rate
    payloads = [payload(i) for i in range(2 * n)]
    raw_bytes = [p.model_dump_json().encode() for p in payloads[n:]]
    t_next = time.monotonic()
    for i in range(n):
        t_next += period
        time.sleep(max(0.0, t_next - time.monotonic()))
        t0 = time.monotonic_ns()
        pub.publish_airdata(payloads[i])
        cost.append((time.monotonic_ns() - t0) * 1e-3)
        sent_pub[i] = t0
    for j in range(n):
        t_next += period
        time.sleep(max(0.0, t_next - time.monotonic()))
        sent_raw[n + j] = time.monotonic_ns()
        raw.put(raw_bytes[j])
    time.sleep(0.3)
    if proc is not None:
        out, _ = proc.communicate("DONE\n", timeout=30)
        recv = {int(k): v for k, v in json.loads(out.strip().splitlines()[-1]).items()}
    else:
        with rec.lock:
            recv = dict(rec.recv)
        sub.undeclare()
        sub_s.close()
    stats = pub.stats()
    raw.undeclare()
    pub.close()
    if router is not None:
        router.close()
    rows = []
    for what, sent in (("ZenohPublisher", sent_pub), ("raw put", sent_raw)):
        lat = [(recv[k] - t) * 1e-3 for k, t in sent.items() if k in recv]
        rows.append((topology, placement, what, len(lat), len(sent), pct(lat, 0.5),
                     pct(lat, 0.99), max(lat)))
    rows.append((topology, placement, "publish_airdata cost", len(cost), n, pct(cost, 0.5),
                 pct(cost, 0.99), max(cost)))
    assert stats["dropped"]["airdata"] == 0, stats
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1000, help="samples per measurement")
    ap.add_argument("--rate", type=float, default=200.0, help="publish rate [Hz]")
    ap.add_argument("--role", choices=("bench", "sub"), default="bench", help=argparse.SUPPRESS)
    ap.add_argument("--mode", default="peer", help=argparse.SUPPRESS)
    ap.add_argument("--connect", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--timeout", type=float, default=120.0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role == "sub":
        return run_subscriber(args)
    from importlib.metadata import version

    print(f"eclipse-zenoh {version('eclipse-zenoh')}, "
          f"{args.n} samples per row at {args.rate:g} Hz, loopback TCP, latency in us")
    head = ("topology", "subscriber", "path", "received", "p50_us", "p99_us", "max_us")
    print(f"| {' | '.join(head)} |")
    print("|" + "---|" * len(head))
    for topology in ("peer", "router"):
        for placement in ("process", "same process"):
            for r in one_run(topology, placement, args.n, args.rate):
                print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]}/{r[4]} | {r[5]:.0f} | {r[6]:.0f} "
                      f"| {r[7]:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
