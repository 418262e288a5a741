#!/usr/bin/env python3
"""Listen to a synthair-companion on Zenoh: a live line per sample, or a CSV of airdata.

The example consumer for users; it needs only eclipse-zenoh (``pip install
'eclipse-zenoh>=1.10,<2'``), not synthair_companion. Payloads are JSON
(``synthair schema`` prints their JSON Schema).

    python tools/zenoh_listen.py                                  # local service, all keys
    python tools/zenoh_listen.py --connect tcp/192.168.1.10:7447 --prefix synthair/1
    python tools/zenoh_listen.py --csv air.csv --duration 600     # record airdata
    python tools/zenoh_listen.py --query                          # get <prefix>/state once

Subscribes to ``<prefix>/**`` (default prefix ``synthair/*``: every vehicle) and watches
the liveliness tokens ``<prefix>/alive``. The zenoh callbacks only queue the samples; the
main thread prints and writes, so a slow terminal never blocks zenoh.
"""

from __future__ import annotations

import argparse
import csv
import json
import queue
import sys
import time

CSV_COLUMNS = (
    "recv_time_s", "key", "t_s", "airspeed_mps", "airspeed_sigma_mps", "pitot_tas_mps",
    "pitot_residual_mps", "wind_n_mps", "wind_e_mps", "wind_d_mps", "wind_n_var",
    "wind_e_var", "wind_d_var", "alpha_deg", "beta_deg", "valid", "converging", "used",
    "faults",
)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", action="append", metavar="EP",
                   help="endpoint to connect to (repeatable; default tcp/127.0.0.1:7447)")
    p.add_argument("--listen", action="append", default=[], metavar="EP",
                   help="endpoint to listen on (repeatable; default none)")
    p.add_argument("--mode", choices=("peer", "client"), default="peer")
    p.add_argument("--scout", action="store_true",
                   help="enable multicast scouting (off by default, like the service)")
    p.add_argument("--prefix", default="synthair/*",
                   help="key prefix (default synthair/*: every vehicle)")
    p.add_argument("--csv", metavar="FILE", help="record airdata samples to this CSV")
    p.add_argument("--quiet", action="store_true", help="no live lines (with --csv)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S s")
    p.add_argument("--until-gone", action="store_true",
                   help="stop when a service seen alive disappears")
    p.add_argument("--query", action="store_true", help="get <prefix>/state once and exit")
    return p.parse_args(argv)


def open_session(args):
    import zenoh

    conf = {
        "mode": args.mode,
        "connect": {"endpoints": args.connect or ["tcp/127.0.0.1:7447"]},
        "listen": {"endpoints": args.listen},
        "scouting": {"multicast": {"enabled": bool(args.scout)}, "gossip": {"enabled": False}},
    }
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


def fmt(key: str, d: dict) -> str:
    topic = key.rsplit("/", 1)[-1]
    if topic == "airdata":
        w = d.get("wind_ned_mps") or [float("nan")] * 3
        pit = d.get("pitot_tas_mps")
        res = d.get("pitot_residual_mps")
        pit_s = "   -  " if pit is None else f"{pit:6.2f}"
        res_s = "   -  " if res is None else f"{res:+6.2f}"
        flags = ",".join(k for k, v in (d.get("faults") or {}).items() if v) or "-"
        return (f"{key} t={d['t_s']:.2f} V={d['airspeed_mps']:6.2f}"
                f"±{d['airspeed_sigma_mps']:.2f} pitot={pit_s} res={res_s} "
                f"wind=({w[0]:+.1f},{w[1]:+.1f},{w[2]:+.1f}) a={d['alpha_deg']:+.1f} "
                f"b={d['beta_deg']:+.1f} {'valid' if d['valid'] else 'INVALID'} faults={flags}")
    if topic == "events":
        return (f"{key} t={d['t_s']:.2f} EVENT {d['kind']} {d['state']} "
                f"({d['criterion']}) {json.dumps(d.get('detail', {}))}")
    if topic == "health":
        z = d.get("zenoh") or {}
        est = d.get("estimator") or {}
        inputs = " ".join(f"{k}:{v.get('rate_hz') or 0:.0f}Hz" for k, v in
                          (d.get("inputs") or {}).items())
        return (f"{key} HEALTH steps={est.get('steps')} converged={est.get('converged')} "
                f"{inputs} zenoh published={sum((z.get('published') or {}).values())} "
                f"dropped={sum((z.get('dropped') or {}).values())}")
    return f"{key} {json.dumps(d)}"


def csv_row(recv: float, key: str, d: dict) -> list:
    w = d.get("wind_ned_mps") or [None] * 3
    v = d.get("wind_var") or [None] * 3
    return [f"{recv:.6f}", key, d.get("t_s"), d.get("airspeed_mps"),
            d.get("airspeed_sigma_mps"), d.get("pitot_tas_mps"), d.get("pitot_residual_mps"),
            *w, *v, d.get("alpha_deg"), d.get("beta_deg"), int(bool(d.get("valid"))),
            int(bool(d.get("converging"))), ";".join(d.get("used") or []),
            json.dumps(d.get("faults") or {}, separators=(",", ":"))]


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        import zenoh
    except ImportError:
        print("eclipse-zenoh is not installed: pip install 'eclipse-zenoh>=1.10,<2'",
              file=sys.stderr)
        return 1
    session = open_session(args)
    if args.query:
        n = 0
        for reply in session.get(f"{args.prefix}/state", timeout=5.0):
            if reply.ok is not None:
                print(reply.ok.payload.to_string())
                n += 1
            else:
                print(f"error: {reply.err.payload.to_string()}", file=sys.stderr)
        session.close()
        if not n:
            print(f"no reply from {args.prefix}/state", file=sys.stderr)
        return 0 if n else 1

    inbox: queue.Queue = queue.Queue(maxsize=10_000)

    def on_sample(sample) -> None:  # zenoh thread: only queue it
        try:
            inbox.put_nowait(("data", str(sample.key_expr), sample.payload.to_bytes(),
                              time.time()))
        except queue.Full:
            pass

    def on_alive(sample) -> None:
        inbox.put(("alive", str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT,
                   time.time()))

    sub = session.declare_subscriber(f"{args.prefix}/**", on_sample)
    alive = session.liveliness().declare_subscriber(f"{args.prefix}/alive", on_alive,
                                                    history=True)
    out = open(args.csv, "w", newline="") if args.csv else None  # noqa: SIM115
    writer = csv.writer(out) if out else None
    if writer:
        writer.writerow(CSV_COLUMNS)
    end = None if args.duration is None else time.monotonic() + args.duration
    seen_alive: set[str] = set()
    try:
        while end is None or time.monotonic() < end:
            try:
                kind, key, body, recv = inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            if kind == "alive":
                print(f"{key} {'ALIVE' if body else 'GONE'}", flush=True)
                if body:
                    seen_alive.add(key)
                elif args.until_gone and key in seen_alive:
                    break
                continue
            if key.endswith("/alive"):
                continue
            try:
                d = json.loads(body)
            except ValueError:
                print(f"{key} (not JSON: {len(body)} bytes)")
                continue
            if writer and key.endswith("/airdata"):
                writer.writerow(csv_row(recv, key, d))
            if not args.quiet:
                print(fmt(key, d), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        # what arrived before the token went is still queued: keep it
        while True:
            try:
                kind, key, body, recv = inbox.get_nowait()
            except queue.Empty:
                break
            if kind == "data" and not key.endswith("/alive"):
                d = json.loads(body)
                if writer and key.endswith("/airdata"):
                    writer.writerow(csv_row(recv, key, d))
                if not args.quiet:
                    print(fmt(key, d), flush=True)
        if out:
            out.close()
        sub.undeclare()
        alive.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
