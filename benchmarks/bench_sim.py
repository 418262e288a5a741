#!/usr/bin/env python3
"""Simulator speed: one hour of flight to a tlog (issue 4 target: < 60 s here).

    .venv/bin/python benchmarks/bench_sim.py [--scenario vsqp-transition] [--hours 1]

Prints the wall time, the real-time factor and the message rate; exits 1 when the
one-hour figure is over the target.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from synthair_companion.sim import SimConfig, simulate_to_files

TARGET_S_PER_HOUR = 60.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="vsqp-transition")
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--truth", action="store_true", help="also write the truth CSV")
    args = ap.parse_args(argv)
    dur = 3600.0 * args.hours
    with tempfile.TemporaryDirectory() as tmp:
        tlog = Path(tmp) / "bench.tlog"
        truth = Path(tmp) / "bench.csv" if args.truth else None
        t0 = time.perf_counter()
        s = simulate_to_files(SimConfig(args.scenario, seed=1, duration_s=dur), tlog, truth)
        el = time.perf_counter() - t0
        size = tlog.stat().st_size
    per_hour = el / args.hours
    print(f"bench_sim: {args.scenario}, {dur:.0f} s of flight -> {s.frames} messages "
          f"({size / 1e6:.1f} MB) in {el:.1f} s: {per_hour:.1f} s per flight hour, "
          f"{dur / el:.0f}x real time, {s.frames / el / 1e3:.0f}k msg/s "
          f"(target < {TARGET_S_PER_HOUR:.0f} s per hour)")
    return 0 if per_hour < TARGET_S_PER_HOUR else 1


if __name__ == "__main__":
    sys.exit(main())
