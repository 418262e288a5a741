#!/usr/bin/env python3
"""Model-input faults isolated, not blamed on the pitot (issue 17, paper Table 4): the
simulated VSQP (``vsqp-transition``), each seed flown with a fault injected and
processed by the monitored pipeline with the ``vsqp`` profile.

    .venv/bin/python benchmarks/bench_isolation.py [--seeds 1 2 ...] [--jobs 2]
        [--faults rpm-zero@120/10 skew-stuck@60 hover-rpm-zero@50/10
        accel-x-bias@120:2/10]   (also: rpm-frozen@120/10,
        rpm-scaled@120:0.5/10; docs/fault-detection.md has their numbers;
        hover-rpm-zero@50/10, accel-x-bias@120:2/10, accel-z-stuck@120/10, ...)

Per flight: the first event the fault raised (its kind, criterion and time), the pitot
detections from the onset on, and the RMS of the synthetic airspeed against the truth
from that event to the end of the fault (forward-flight steps), beside the RMS of the
same seed flown without the fault on the same steps (the filter's own error there). The
time of a stuck skew counts from when the wing carries the vehicle, the hover rotors
stopped (``wing_borne_from``): while they carry it, a skew held at 0 is hardly wrong. Targets
(issue 17): the right kind within 4 s, no pitot detection, the RMS within 1.5 m/s.
Default seeds 1-24 (1-12 are the issue's, 13-24 held out), four faults: about 4 min on
two cores.

``--fitted``: each seed's airframe is identified first, as its user would (``synthair
fit`` with the ``vsqp`` template on a healthy flight of the same airframe, flight seed
1000 + N), and both of its flights are processed with that profile instead of the
template: the filter's own error is then that of an identified model (issue 19), not
of a +-15 % one.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from airframes import identified_profile

from synthair_companion.evaluation.truth import at, phase_at, read_truth
from synthair_companion.faults import parse_fault
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from synthair_companion.sim import SimConfig, simulate_to_files

SCENARIO = "vsqp-transition"
EXPECTED = {"rpm": "rpm_fault", "hover_rpm": "rpm_fault", "skew": "skew_fault",
            "accel": "accel_fault"}


def wing_borne_from(results, onset: float, prof) -> float | None:
    """The first time from ``onset`` on that the hover rotors read stopped (below 10 %
    of their idle) and stay so for 2 s: from then the wing carries the vehicle."""
    idle = prof.model.hover.min_rpm if prof.model.hover is not None else 0.0
    t = np.array([r.rx_s for r in results])
    hov = np.array([r.inputs.hover_rpm if r.inputs is not None
                    and r.inputs.hover_rpm is not None else np.nan for r in results])
    stopped = hov < 0.1 * idle
    for i in np.flatnonzero((t >= onset) & stopped):
        k = (t >= t[i]) & (t <= t[i] + 2.0)
        if np.all(stopped[k]):
            return float(t[i])
    return None


def identify(job: tuple[int, str]) -> str:
    seed, tmp = job
    return str(identified_profile(SCENARIO, seed, "vsqp", tmp))


def fly(job: tuple[str, int, str, str]) -> dict:
    spec, seed, tmp, profile = job
    fault = parse_fault(spec)
    tlog = Path(tmp) / f"{seed}-{spec.replace('/', '_')}.tlog"
    truth = tlog.with_suffix(".csv")
    simulate_to_files(SimConfig(SCENARIO, seed=seed, faults=[spec]), tlog, truth)
    prof = load_profile(profile)
    mp = MonitoredPipeline(prof)
    run = process_tlog(tlog, prof, pipeline=mp, parallel=False)
    tr = read_truth(truth)
    t = tr["t_s"]
    t0 = t[0]
    onset = t0 + fault.t_start_s
    end = onset + fault.duration_s if fault.duration_s is not None else t[-1]
    ref = onset
    if fault.target == "skew":
        ref = wing_borne_from(run.results, onset, prof) or onset
    first = next((e for e in mp.events if e.state == "detected" and e.t_s >= onset
                  and e.kind != "pitot_fault"), None)
    pitot = [round(e.t_s - ref, 2) for e in mp.events
             if e.kind == "pitot_fault" and e.state == "detected" and e.t_s >= onset]
    start = first.t_s if first is not None else ref
    rx = np.array([r.rx_s for r in run.results])
    k = (rx >= start) & (rx <= end)
    k[k] = phase_at(tr, rx[k]) == "forward"
    err = np.array([r.airspeed_mps for r in run.results])[k] - at(tr, "tas_true_mps", rx[k])
    # the same seed without the fault, on the same forward-flight steps: the filter's own
    # error there, which no isolation can beat
    tlog_h = Path(tmp) / f"{seed}-healthy-{spec.replace('/', '_')}.tlog"
    simulate_to_files(SimConfig(SCENARIO, seed=seed), tlog_h, tlog_h.with_suffix(".csv"))
    healthy = process_tlog(tlog_h, prof, pipeline=MonitoredPipeline(prof), parallel=False)
    rx_h = np.array([r.rx_s for r in healthy.results])
    kh = (rx_h >= start) & (rx_h <= end)
    kh[kh] = phase_at(tr, rx_h[kh]) == "forward"
    err_h = (np.array([r.airspeed_mps for r in healthy.results])[kh]
             - at(tr, "tas_true_mps", rx_h[kh]))
    return {
        "spec": spec, "seed": seed, "target": fault.target,
        "kind": first.kind if first else None,
        "criterion": first.criterion if first else None,
        "after_s": round(first.t_s - ref, 2) if first else None,
        "pitot": pitot,
        "rms": float(np.sqrt(np.mean(np.square(err)))) if err.size else float("nan"),
        "rms_healthy": float(np.sqrt(np.mean(np.square(err_h)))) if err_h.size else float("nan"),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(1, 25)))
    ap.add_argument("--faults", nargs="+", default=["rpm-zero@120/10", "skew-stuck@60",
                                                    "hover-rpm-zero@50/10",
                                                    "accel-x-bias@120:2/10"])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--fitted", action="store_true",
                    help="process each seed with its airframe's fitted profile (docstring)")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
            profiles = dict.fromkeys(args.seeds, "vsqp")
            if args.fitted:
                fitted = pool.map(identify, [(s, tmp) for s in args.seeds])
                profiles = dict(zip(args.seeds, fitted, strict=True))
            jobs = [(f, s, tmp, profiles[s]) for f in args.faults for s in args.seeds]
            out = list(pool.imap(fly, jobs))
    for spec in args.faults:
        rows = [r for r in out if r["spec"] == spec]
        want = EXPECTED.get(rows[0]["target"], "?")
        print(f"\n{spec} on {SCENARIO}, seeds {args.seeds[0]}-{args.seeds[-1]}"
              + (", each airframe's fitted profile" if args.fitted else ""))
        print(" seed  first event                              after [s]  pitot  RMS [m/s]"
              "  healthy")
        for r in rows:
            ev = f"{r['kind']} ({r['criterion']})" if r["kind"] else "none"
            after = f"{r['after_s']:.2f}" if r["after_s"] is not None else "-"
            print(f" {r['seed']:>4}  {ev:<40} {after:>9}  {len(r['pitot']):>5}  "
                  f"{r['rms']:9.2f}  {r['rms_healthy']:7.2f}")
        right = [r for r in rows if r["kind"] == want]
        fast = [r for r in right if r["after_s"] is not None and r["after_s"] <= 4.0]
        rms = np.array([r["rms"] for r in right])
        scored = rms[np.isfinite(rms)]
        healthy = np.array([r["rms_healthy"] for r in right])[np.isfinite(rms)]
        rms_text = (f"RMS median {np.median(scored):.2f} m/s, "
                    f"{int(np.sum(scored <= 1.5))}/{len(scored)} within 1.5 m/s (the "
                    f"fault-free flight on the same steps: median {np.median(healthy):.2f}, "
                    f"{int(np.sum(healthy <= 1.5))}/{len(scored)} within 1.5)"
                    if scored.size else "no forward flight while named (RMS not scored)")
        print(f" {want}: {len(right)}/{len(rows)} flights, {len(fast)} within 4 s; "
              f"flights with a pitot detection: {sum(bool(r['pitot']) for r in rows)}; "
              + rms_text)
    print(f"\n{len(out)} flights in {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
