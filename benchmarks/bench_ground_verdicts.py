#!/usr/bin/env python3
"""Pitot events on the ground, counted (issue 17): every shipped simulated scenario
(the ``jsbsim-*`` flights start and end in the air), seeds 1-12, healthy, at its
default duration, processed by the monitored pipeline with its vehicle's profile.

    .venv/bin/python benchmarks/bench_ground_verdicts.py [--seeds 1 2 ...] [--jobs 2]

An event "on the ground" is one the truth puts on the ground (``in_air`` 0), or less
than ``--margin`` seconds (default 3) after a touchdown or before a liftoff. Target:
none. Every other pitot event of these healthy flights is listed too: an in-air false
alarm, the false-alarm budget's business (``bench_false_alarms.py``). Exit 1 if any
event is on the ground. About 2 minutes on two cores.
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from synthair_companion.sim import (
    PROFILE_OF,
    SCENARIOS,
    SimConfig,
    build_scenario,
    simulate_to_files,
)

MARGIN_S = 3.0


def fly(job: tuple[str, int, str, float]) -> tuple[str, int, list[tuple[float, str, bool]]]:
    """(scenario, seed, [(seconds into the flight, criterion, on the ground)])."""
    scenario, seed, tmp, margin = job
    tlog, truth = Path(tmp) / f"{scenario}-{seed}.tlog", Path(tmp) / f"{scenario}-{seed}.csv"
    simulate_to_files(SimConfig(scenario, seed=seed), tlog, truth)
    prof = load_profile(PROFILE_OF[build_scenario(scenario).vehicle])
    mp = MonitoredPipeline(prof)
    process_tlog(tlog, prof, pipeline=mp, keep_results=False, parallel=False)
    with open(truth) as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t_s"]) for r in rows])
    in_air = np.array([r["in_air"] == "1" for r in rows])
    edges = t[1:][in_air[1:] != in_air[:-1]]
    out = []
    for ev in mp.events:
        if ev.kind != "pitot_fault" or ev.state != "detected":
            continue
        k = min(int(np.searchsorted(t, ev.t_s)), len(t) - 1)
        ground = not in_air[k] or bool(np.any(np.abs(edges - ev.t_s) < margin))
        out.append((round(ev.t_s - t[0], 2), ev.criterion, ground))
    tlog.unlink()
    truth.unlink()
    return scenario, seed, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(1, 13)))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--margin", type=float, default=MARGIN_S,
                    help="seconds around a touchdown or liftoff that count as the ground")
    args = ap.parse_args()
    scenarios = [s for s in SCENARIOS if not s.startswith("jsbsim-")]
    t0 = time.perf_counter()
    found: dict[str, list] = {s: [] for s in scenarios}
    with tempfile.TemporaryDirectory(prefix="synthair-ground-") as tmp:
        jobs = [(s, k, tmp, args.margin) for s in scenarios for k in args.seeds]
        with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
            for scenario, seed, events in pool.imap_unordered(fly, jobs):
                found[scenario] += [(seed, *e) for e in events]
    seeds = f"seeds {min(args.seeds)}-{max(args.seeds)}" if args.seeds else "no seeds"
    print(f"healthy simulated flights, {seeds}, default durations "
          f"({time.perf_counter() - t0:.0f} s)")
    print(f"{'scenario':20s} {'flights':>7s} {'on the ground':>13s} {'in the air':>10s}")
    on_ground = 0
    for s in scenarios:
        g = sum(1 for e in found[s] if e[3])
        on_ground += g
        print(f"{s:20s} {len(args.seeds):7d} {g:13d} {len(found[s]) - g:10d}")
    for s in scenarios:
        for seed, t, criterion, ground in sorted(found[s]):
            print(f"  {s} seed {seed}: {criterion} at {t:.2f} s"
                  f"{' ON THE GROUND' if ground else ''}")
    print(f"pitot events on the ground: {on_ground} (target 0): "
          f"{'met' if on_ground == 0 else 'NOT met'}")
    return 0 if on_ground == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
