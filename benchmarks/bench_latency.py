#!/usr/bin/env python3
"""Daemon latency: from the arrival of the datagram that completes a filter step to
the AIRSPEED datagram leaving (issue 5 target: p99 <= 5 ms here).

    .venv/bin/python benchmarks/bench_latency.py [--speed 4] [--start S] [--end S]
                                                 [--log LOG.tlog]

The daemon runs in this process, alone on its event loop, as deployed (under the
unit's MemoryDenyWriteExecute setting, ``deployed.py``); the source is
``synthair replay`` in a separate process sending the shared real flight over UDP
loopback at ``--speed``. The daemon's trace (``Daemon.trace``) stamps
``time.perf_counter_ns()`` (CLOCK_MONOTONIC):

- *arrival*: entry of the UDP link's ``datagram_received`` callback for the datagram
  that carried the step's completing message (``Daemon.enable_trace`` wraps the link
  instance); a second row starts when that message reaches the daemon's listener,
  called synchronously after the framing (no task switch, no queue);
- *sent*: right after the AIRSPEED (and its NAMED_VALUE_FLOATs) were handed to the
  kernel with ``sendto`` on every link.

So the figure is the time the datagram spends in the service (decode, pipeline step,
monitors, encoding, packing, send), not the kernel's socket path or the event loop's
wake-up before ``datagram_received``. Prints a table; exits 1 when p99 is over the
target.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import subprocess
import sys
from pathlib import Path

from deployed import restrict_as_the_unit  # benchmarks/, beside this

#: the installed unit's MemoryDenyWriteExecute, applied before the package is imported
UNIT_MODE = restrict_as_the_unit() if __name__ == "__main__" else "as imported"

from synthair_companion.service.daemon import Daemon  # noqa: E402
from synthair_companion.settings.profile import load_profile  # noqa: E402
from synthair_companion.settings.service import ServiceConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "tests" / "data" / "alfa_carbonz_2018-07-18_engine_failure.tlog"
TARGET_P99_MS = 5.0


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, round(q / 100.0 * (len(s) - 1))))]


async def measure(log: Path, speed: float, start: float | None, end: float | None):
    cfg = ServiceConfig.model_validate({"mavlink": {"links": ["udpin:127.0.0.1:0"]},
                                        "zenoh": {"enabled": False},
                                        "health": {"log_interval_s": 0}})
    d = Daemon(load_profile("kinematic"), cfg)
    d.enable_trace()
    await d.start()
    port = d._links[0].local_address[1]
    cmd = [sys.executable, "-m", "synthair_companion", "replay", str(log), "--to",
           f"udpout:127.0.0.1:{port}", "--speed", str(speed), "--quiet"]
    if start is not None:
        cmd += ["--start", str(start)]
    if end is not None:
        cmd += ["--end", str(end)]
    proc = await asyncio.create_subprocess_exec(*cmd, cwd=ROOT, stderr=subprocess.DEVNULL)
    await proc.wait()
    await asyncio.sleep(0.2)
    await d.close()
    return d


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--log", type=Path, default=LOG)
    ap.add_argument("--speed", type=float, default=4.0)
    ap.add_argument("--start", type=float)
    ap.add_argument("--end", type=float)
    args = ap.parse_args(argv)
    d = asyncio.run(measure(args.log, args.speed, args.start, args.end))
    tr = d.trace
    assert tr is not None
    lat = [(s - a) / 1e6 for a, s in zip(tr.datagram_ns, tr.sent_ns, strict=True)]
    lat_l = [(s - a) / 1e6 for a, s in zip(tr.arrive_ns, tr.sent_ns, strict=True)]
    if not lat:
        print("bench_latency: no AIRSPEED was sent (no filter step)")
        return 1
    c = d.counters
    print(f"bench_latency ({UNIT_MODE}): {args.log.name} at {args.speed:g}x, "
          f"{c['messages']} messages, {c['steps']} steps, {c['airspeed_sent']} AIRSPEED sent, "
          f"{c['handler_errors']} handler errors")
    print()
    print("| datagram completing a step -> AIRSPEED sent | n | p50 ms | p90 ms | p99 ms "
          "| max ms | mean ms |")
    print("|---|---|---|---|---|---|---|")
    for label, xs in (("from datagram_received (the edge)", lat),
                      ("from the listener (after framing)", lat_l)):
        print(f"| {label} | {len(xs)} | {_pct(xs, 50):.3f} | {_pct(xs, 90):.3f} | "
              f"{_pct(xs, 99):.3f} | {max(xs):.3f} | {statistics.fmean(xs):.3f} |")
    p99 = _pct(lat, 99)
    ok = p99 <= TARGET_P99_MS
    print(f"\ntarget p99 <= {TARGET_P99_MS:g} ms: {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
