#!/usr/bin/env python3
"""`synthair fit` on simulated airframes: fit on one flight, judge on another (issue 19).

For each airframe seed N the simulator's truth coefficients are the nominal VSQP's
perturbed by +-15 % (``--airframe-seed N``). Flight A (``--seed 100+N``) is fitted with
the ``vsqp`` template; flight B (``--seed 200+N``: other turbulence, noise and timing,
the same airframe) is scored against the truth with the template and with the fitted
profile, per phase.

    .venv/bin/python tools/fit_accuracy.py [--airframes 1 2 ... 12] [--jobs 2]

Issue 19 target on flight B: forward <= 0.9 m/s and overall <= 1.2 m/s on every
airframe, median forward <= 0.6 m/s.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sim_accuracy import evaluate  # noqa: E402

from synthair_companion.fitting import DEFAULT_PRIOR, coefficients, fit, load_samples  # noqa: E402
from synthair_companion.settings.profile import load_profile  # noqa: E402
from synthair_companion.sim import SimConfig, simulate_to_files  # noqa: E402
from synthair_companion.sim.engine import Simulation  # noqa: E402

TARGET_FORWARD_MPS = 0.9
TARGET_OVERALL_MPS = 1.2
TARGET_MEDIAN_FORWARD_MPS = 0.6


def one(airframe: int, scenario: str, wd: Path, prior: float) -> dict:
    prof = load_profile("vsqp")
    paths = {}
    for flight, seed in (("A", 100 + airframe), ("B", 200 + airframe)):
        tlog, truth = wd / f"af{airframe}-{flight}.tlog", wd / f"af{airframe}-{flight}.csv"
        simulate_to_files(SimConfig(scenario, seed=seed, airframe_seed=airframe), tlog, truth)
        paths[flight] = (tlog, truth)
    samples, _ = load_samples(paths["A"][0], prof)
    res = fit(samples, prof, prior)
    truth = coefficients(Simulation(SimConfig(scenario, seed=airframe)).truth_model_section)
    errs = [(abs(c.template * t / tc.template - 1.0), c.name) for c, t, tc, e in
            zip(res.coefficients, res.theta, truth, res.excited, strict=True) if e]
    out = {"airframe": airframe, "excited": int(res.excited.sum()), "n": len(res.excited),
           "held": res.rms["held"], "worst": max(errs)}
    for name, p in (("template", prof), ("fitted", res.profile)):
        acc = evaluate(*paths["B"], p, airframe, "force-model")
        out[name] = acc.rms
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--airframes", type=int, nargs="+", default=list(range(1, 13)))
    ap.add_argument("--scenario", default="vsqp-transition")
    ap.add_argument("--prior", type=float, default=DEFAULT_PRIOR)
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args(argv)
    print(f"{args.scenario}: fit on flight A (seed 100+N), RMS airspeed error on flight B "
          f"(seed 200+N) of airframe N [m/s], prior {args.prior:g}")
    print(f"{'airframe':>8}  {'excited':>7}  {'template: fwd':>13} {'overall':>7}  "
          f"{'fitted: fwd':>11} {'overall':>7}  {'hover':>5} {'trans':>5}  "
          "worst excited coefficient vs truth")
    rows = []
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(args.jobs) as ex:
        futs = [ex.submit(one, a, args.scenario, Path(tmp), args.prior) for a in args.airframes]
        for f in futs:
            r = f.result()
            rows.append(r)
            t, g = r["template"], r["fitted"]
            print(f"{r['airframe']:>8}  {r['excited']:>3}/{r['n']:<3}  {t['forward']:13.2f} "
                  f"{t['overall']:7.2f}  {g['forward']:11.2f} {g['overall']:7.2f}  "
                  f"{g['hover']:5.2f} {g['transition']:5.2f}  "
                  f"{100 * r['worst'][0]:4.1f} % {r['worst'][1]}", flush=True)
    for name in ("template", "fitted"):
        fwd = [r[name]["forward"] for r in rows]
        ov = [r[name]["overall"] for r in rows]
        ok = (max(fwd) <= TARGET_FORWARD_MPS and max(ov) <= TARGET_OVERALL_MPS
              and statistics.median(fwd) <= TARGET_MEDIAN_FORWARD_MPS)
        print(f"{name}: forward median {statistics.median(fwd):.2f}, worst {max(fwd):.2f}; "
              f"overall median {statistics.median(ov):.2f}, worst {max(ov):.2f}; target "
              f"(forward <= {TARGET_FORWARD_MPS}, overall <= {TARGET_OVERALL_MPS}, median "
              f"forward <= {TARGET_MEDIAN_FORWARD_MPS}) {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
