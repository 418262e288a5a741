#!/usr/bin/env python3
"""False alarms per flight hour on 40 hours of healthy simulated flight, counted per
stage (issue 17: "budgets, counted, never extrapolated").

    .venv/bin/python benchmarks/bench_false_alarms.py [--flights fixedwing-straight:light
        ...] [--seeds 31 32 ...] [--hours 1] [--config F] [--jobs 2]

Each (scenario and turbulence, seed) is flown healthy for ``--hours`` (nothing injected,
the truth perturbed and turbulent as in ``synthair sim``) and processed by the
monitored pipeline with its vehicle's profile. Every detection is a false alarm,
counted by stage: ``failed`` (the action: PITOT_FLT, an exclusion; every sensor kind)
and ``suspect`` (a warning only). Rates are per hour the pitot monitor gave verdicts
("judged": in air, fast enough, converged), with the one-sided 95 % Poisson upper bound
(3.0 alarms at zero: no alarm is not a zero rate), against the budgets: failed at most
0.05 per hour, suspect at most 0.5.

Defaults: fixed wing, quadplane and VSQP in light and moderate Dryden turbulence, five
flights of 1 h for each of seeds 31-38 (40 h); the tests fly seeds 1-24. ``--config``: a
service config TOML whose ``[monitors]`` replace the defaults (as
``tools/detection_table.py --config``), to weigh a threshold before shipping it.
``--fitted``: a vehicle whose profile has a force model by default (the VSQP) flies
each seed's airframe identified first (``airframes.py``: ``synthair fit`` on a healthy
flight of it), as its user would; the others keep their profile.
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

from airframes import identified_profile

from synthair_companion.monitors.config import MonitorsSection
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from synthair_companion.settings.service import load_config
from synthair_companion.sim import PROFILE_OF, SimConfig, build_scenario, simulate_to_files
from synthair_companion.sim.atmosphere import TURBULENCE_W20_MPS
from synthair_companion.sim.scenarios import SCENARIOS as SIM_SCENARIOS

#: scenario:turbulence. Light turbulence offers the lift test; moderate turns its
#: reference off on the fixed wing (gap RMS above max_rms_mps) and raises every
#: threshold with the residual's noise. The VSQP flies hover, transitions and forward
#: flight.
FLIGHTS = ("fixedwing-straight:light", "fixedwing-loiter:moderate",
           "quadplane-mission:light", "quadplane-mission:moderate",
           "vsqp-transition:moderate")
SEEDS = tuple(range(31, 39))
#: the budgets per judged hour (issue 17)
BUDGET = {"failed": 0.05, "suspect": 0.5}


@dataclass
class Flight:
    scenario: str
    turbulence: str
    seed: int
    hours: float = 0.0
    judged_h: float = 0.0
    lift_h: float = 0.0
    #: (seconds into the log, kind, criterion, stage) of every detection
    alarms: list[tuple[float, str, str, str]] = field(default_factory=list)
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


def fly(job: tuple[str, str, int, float, MonitorsSection | None, bool]) -> Flight:
    scenario, turbulence, seed, hours, monitors, fitted = job
    out = Flight(scenario, turbulence, seed, hours)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tlog = Path(tmp) / "healthy.tlog"
        simulate_to_files(SimConfig(scenario, seed=seed, duration_s=3600.0 * hours,
                                    turbulence=turbulence), tlog)
        profile = load_profile(PROFILE_OF[build_scenario(scenario).vehicle])
        if fitted and profile.estimator_name(None) == "force-model":
            profile = load_profile(str(identified_profile(
                scenario, seed, PROFILE_OF[build_scenario(scenario).vehicle], tmp,
                turbulence)))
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
    out.alarms = [(round(e.t_s - run.log_start_rx_s, 1), e.kind, e.criterion, e.stage)
                  for e in mp.events if e.state == "detected"]
    out.wall_s = time.perf_counter() - t0
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--flights", nargs="+", default=list(FLIGHTS),
                    help="scenario:turbulence (light, moderate, severe, none)")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    ap.add_argument("--hours", type=float, default=1.0, help="per flight (default 1)")
    ap.add_argument("--config", type=Path,
                    help="service config TOML: its [monitors] replace the defaults")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--fitted", action="store_true",
                    help="fly the force-model vehicles' airframes identified first (docstring)")
    args = ap.parse_args(argv)
    monitors = load_config(args.config)[1].monitors if args.config else None
    pairs = [f.split(":", 1) if ":" in f else (f, "") for f in args.flights]
    for sc, turb in pairs:
        if sc not in SIM_SCENARIOS:
            ap.error(f"--flights: unknown scenario {sc!r} (known: {', '.join(SIM_SCENARIOS)})")
        if turb and turb not in TURBULENCE_W20_MPS:
            ap.error(f"--flights: unknown turbulence {turb!r} "
                     f"(known: {', '.join(TURBULENCE_W20_MPS)})")
    jobs = [(sc, turb or build_scenario(sc).turbulence, seed, args.hours, monitors,
             args.fitted) for sc, turb in pairs for seed in args.seeds]
    print(f"bench_false_alarms: {len(jobs)} healthy flights of {args.hours:g} h "
          f"({', '.join(args.flights)}; seeds {' '.join(map(str, args.seeds))}) "
          f"on {args.jobs} processes" + ("; force-model airframes identified first"
                                         if args.fitted else ""), flush=True)
    t0 = time.perf_counter()
    flights: list[Flight] = []
    if args.jobs > 1 and "fork" in multiprocessing.get_all_start_methods():
        with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
            for f in pool.imap_unordered(fly, jobs):
                flights.append(f)
                _row(f, len(flights), len(jobs), time.perf_counter() - t0)
    else:
        for j in jobs:
            flights.append(fly(j))
            _row(flights[-1], len(flights), len(jobs), time.perf_counter() - t0)
    judged = sum(f.judged_h for f in flights)
    lift_h = sum(f.lift_h for f in flights)
    print(f"\n{sum(f.hours for f in flights):.1f} h flown, {judged:.1f} h judged "
          f"({lift_h:.1f} h with the lift test offered), seeds "
          f"{' '.join(map(str, args.seeds))}, {time.perf_counter() - t0:.0f} s")
    print(f"{'stage':8s} {'alarm':26s} {'count':>5s} {'per h judged':>12s} "
          f"{'95% upper':>10s} {'budget':>7s}")
    for stage in ("failed", "suspect"):
        by = Counter((k, c) for f in flights for _, k, c, st in f.alarms if st == stage)
        total = sum(by.values())
        for (kind, crit), n in sorted(by.items()):
            print(f"{stage:8s} {f'{kind} {crit}':26s} {n:5d} {n / max(judged, 1e-9):12.3f}")
        rate = total / max(judged, 1e-9)
        verdict = "within" if rate <= BUDGET[stage] else "OVER"
        print(f"{stage:8s} {'all':26s} {total:5d} {rate:12.3f} "
              f"{poisson_upper(total) / max(judged, 1e-9):10.3f} {BUDGET[stage]:7.2f} "
              f"{verdict}")
    return 0


def _row(f: Flight, i: int, n: int, elapsed_s: float) -> None:
    alarms = ", ".join(f"{k.split('_')[0]} {c} ({st}) {t:.0f} s"
                       for t, k, c, st in f.alarms) or "none"
    print(f"  [{i}/{n}, {elapsed_s:.0f} s] {f.scenario}:{f.turbulence} seed {f.seed}: "
          f"judged {f.judged_h:.2f} h (lift {f.lift_h:.2f} h), {f.wall_s:.0f} s; "
          f"alarms: {alarms}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
