#!/usr/bin/env python3
"""False alarms per flight hour on long healthy simulated flights (issue 3: "never cry
wolf"), by criterion.

    .venv/bin/python benchmarks/bench_false_alarms.py [--scenarios fixedwing-straight
        quadplane-mission vsqp-transition] [--seeds 3 4 5 6 7] [--hours 1] [--config F]

The shared real flight gives the lift test 1.8 min of healthy data, too little to see a
rate of one per hour; ``synthair thresholds`` can only extrapolate it (Rice's formula).
This counts it. Each (scenario, seed) is flown healthy for ``--hours`` (nothing
injected, the truth perturbed and turbulent as in ``synthair sim``) and processed by
the monitored pipeline with its vehicle's profile; every ``pitot_fault`` and
``gnss_fault`` detected is a false alarm. Rates are per hour the pitot monitor gave
verdicts ("judged": in air, fast enough, converged), with the one-sided 95 % Poisson
upper bound (3.0 per hour at zero alarms in one hour judged: no alarm is not a zero
rate).

``--config``: a service config TOML whose ``[monitors]`` replace the defaults (as
``tools/detection_table.py --config``), to weigh a threshold before shipping it.
Seeds 3-7 by default: the tests fly seeds 1 and 2 at the scenarios' default durations.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from synthair_companion.monitors.config import MonitorsSection
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from synthair_companion.settings.service import load_config
from synthair_companion.sim import PROFILE_OF, SimConfig, build_scenario, simulate_to_files

#: fixed-wing and quadplane in light turbulence (the lift test is offered there), and
#: the VSQP's hover, transitions and forward flight. fixedwing-loiter's moderate
#: turbulence turns the lift reference off (gap RMS above max_rms_mps) and has its own
#: known alarm (tests/acceptance/test_sim_no_false_alarms.py).
SCENARIOS = ("fixedwing-straight", "quadplane-mission", "vsqp-transition")


@dataclass
class Flight:
    scenario: str
    seed: int
    hours: float = 0.0
    judged_h: float = 0.0
    lift_h: float = 0.0
    #: (seconds into the log, kind, criterion) of every detection
    alarms: list[tuple[float, str, str]] = field(default_factory=list)
    wall_s: float = 0.0


def poisson_upper(n: int, conf: float = 0.95) -> float:
    """One-sided upper confidence bound on a Poisson mean given n events (by bisection
    on P(N <= n | mu) = 1 - conf)."""
    def cdf(mu: float) -> float:
        term = total = math.exp(-mu)
        for k in range(1, n + 1):
            term *= mu / k
            total += term
        return total
    lo, hi = 0.0, 10.0 + 5.0 * n
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cdf(mid) > 1.0 - conf else (lo, mid)
    return hi


def fly(job: tuple[str, int, float, MonitorsSection | None]) -> Flight:
    scenario, seed, hours, monitors = job
    out = Flight(scenario, seed, hours)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tlog = Path(tmp) / "healthy.tlog"
        simulate_to_files(SimConfig(scenario, seed=seed, duration_s=3600.0 * hours), tlog)
        profile = load_profile(PROFILE_OF[build_scenario(scenario).vehicle])
        mp = MonitoredPipeline(profile, cfg=monitors)
        pm = mp.pitot
        sample = pm.sample
        last: list[float] = []

        def counted(t_s, pitot_tas, syn, rx_s=None):
            # the time each pitot sample stands for, where a verdict was possible
            ev = sample(t_s, pitot_tas, syn, rx_s)
            if last and 0.0 < t_s - last[0] < 1.0 and pm.suspended_reason is None:
                out.judged_h += (t_s - last[0]) / 3600.0
                if pm.lift_score_sigma is not None:
                    out.lift_h += (t_s - last[0]) / 3600.0
            last[:] = [t_s]
            return ev

        pm.sample = counted
        # one process: this runs in a pool worker, which cannot start the offline one
        run = process_tlog(tlog, profile, pipeline=mp, parallel=False, keep_results=False)
    out.alarms = [(round(e.t_s - run.log_start_rx_s, 1), e.kind, e.criterion)
                  for e in mp.events if e.state == "detected"
                  and e.kind in ("pitot_fault", "gnss_fault")]
    out.wall_s = time.perf_counter() - t0
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 4, 5, 6, 7])
    ap.add_argument("--hours", type=float, default=1.0, help="per flight (default 1)")
    ap.add_argument("--config", type=Path,
                    help="service config TOML: its [monitors] replace the defaults")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    args = ap.parse_args(argv)
    monitors = load_config(args.config)[1].monitors if args.config else None
    jobs = [(sc, seed, args.hours, monitors) for sc in args.scenarios for seed in args.seeds]
    print(f"bench_false_alarms: {len(jobs)} healthy flights of {args.hours:g} h "
          f"on {args.jobs} processes", flush=True)
    t0 = time.perf_counter()
    flights: list[Flight] = []
    if args.jobs > 1 and "fork" in multiprocessing.get_all_start_methods():
        with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
            for f in pool.imap(fly, jobs):
                flights.append(f)
                _row(f)
    else:
        for j in jobs:
            flights.append(fly(j))
            _row(flights[-1])
    judged = sum(f.judged_h for f in flights)
    lift_h = sum(f.lift_h for f in flights)
    by = Counter((k, c) for f in flights for _, k, c in f.alarms)
    print(f"\n{sum(f.hours for f in flights):.1f} h flown, {judged:.1f} h judged "
          f"({lift_h:.1f} h with the lift test offered), {time.perf_counter() - t0:.0f} s")
    print(f"{'alarm':28s} {'count':>5s} {'per h judged':>12s} {'95% upper':>10s}")
    total = sum(by.values())
    for (kind, crit), n in sorted(by.items()) + [(("all", ""), total)]:
        label = f"{kind} {crit}".strip()
        print(f"{label:28s} {n:5d} {n / judged:12.2f} {poisson_upper(n) / judged:10.2f}"
              if judged > 0 else f"{label:28s} {n:5d}")
    return 0


def _row(f: Flight) -> None:
    alarms = ", ".join(f"{k.split('_')[0]} {c} {t:.0f} s" for t, k, c in f.alarms) or "none"
    print(f"  {f.scenario:20s} seed {f.seed}: judged {f.judged_h:.2f} h (lift "
          f"{f.lift_h:.2f} h), {f.wall_s:.0f} s; alarms: {alarms}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
