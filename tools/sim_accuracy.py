#!/usr/bin/env python3
"""Accuracy of the force-model estimator on simulated flights (issue 4).

Simulates ``vsqp-transition`` (6 m/s wind, moderate Dryden turbulence, truth force
model perturbed +-15 %), runs the estimator core through ``offline.process_tlog``
with the ``vsqp`` profile and prints the RMS airspeed error per phase against the
truth ``tas_true_mps`` (matched by time: result.rx_s vs truth t_s, linear
interpolation). Phases are the truth's (VSQP: skew < 30 deg hover, 30-80 deg
transition, >= 80 deg forward, paper Table 6). Only airborne estimator outputs
flagged valid (after the quick-convergence window) count; "all" also counts the
converging ones.

    .venv/bin/python tools/sim_accuracy.py [--seeds 1 2 3] [--scenario vsqp-transition]
    .venv/bin/python tools/sim_accuracy.py --scenario jsbsim-loiter --profile c172 \
        --estimator kinematic

Issue 4 target: overall RMS <= 1.2 m/s, forward <= 0.9 m/s.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import Profile, load_profile
from synthair_companion.sim import SimConfig, simulate_to_files
from synthair_companion.sim.config import TRUTH_COLUMNS

PHASES = ("hover", "transition", "forward")
TARGET_OVERALL_MPS = 1.2
TARGET_FORWARD_MPS = 0.9


@dataclass
class Accuracy:
    seed: int
    rms: dict[str, float]
    mean: dict[str, float]
    n: dict[str, int]
    rms_all_outputs: float


def read_truth(path: Path) -> dict[str, np.ndarray]:
    cols: dict[str, list] = {c: [] for c in TRUTH_COLUMNS}
    with open(path) as fh:
        header = fh.readline().strip().split(",")
        for line in fh:
            for c, x in zip(header, line.rstrip("\n").split(","), strict=True):
                cols[c].append(x)
    out = {c: np.array(v, dtype=float) for c, v in cols.items() if c != "phase"}
    out["phase"] = np.array(cols["phase"])
    return out


def evaluate(tlog: Path, truth_csv: Path, profile_name: str | Profile = "vsqp", seed: int = 0,
             estimator: str = "force-model", run=None) -> Accuracy:
    """``profile_name``: a profile's name, or the Profile itself (a modified one).
    ``run``: ``process_tlog(tlog, profile, estimator)`` if the caller has it already."""
    truth = read_truth(truth_csv)
    prof = load_profile(profile_name) if isinstance(profile_name, str) else profile_name
    if run is None:
        run = process_tlog(tlog, prof, estimator)
    t_truth = truth["t_s"]
    rx = np.array([r.rx_s for r in run.results])
    est = np.array([r.airspeed_mps for r in run.results])
    valid = np.array([r.valid for r in run.results], dtype=bool)
    tas = np.interp(rx, t_truth, truth["tas_true_mps"])
    idx = np.clip(np.searchsorted(t_truth, rx), 0, len(t_truth) - 1)
    in_air = truth["in_air"][idx] > 0.5
    phase = truth["phase"][idx]
    err = est - tas
    rms, mean, n = {}, {}, {}
    sel_all = in_air & valid
    for name, sel in [(p, sel_all & (phase == p)) for p in PHASES] + [("overall", sel_all)]:
        n[name] = int(sel.sum())
        rms[name] = float(np.sqrt(np.mean(err[sel] ** 2))) if sel.any() else math.nan
        mean[name] = float(np.mean(err[sel])) if sel.any() else math.nan
    rms_all = float(np.sqrt(np.mean(err[in_air] ** 2))) if in_air.any() else math.nan
    return Accuracy(seed, rms, mean, n, rms_all)


def run_seed(scenario: str, seed: int, workdir: Path, duration: float | None = None,
             perturbation: float = 0.15, profile: str = "vsqp",
             estimator: str = "force-model", perturb_by: str = "coefficient") -> Accuracy:
    tlog = workdir / f"{scenario}-{seed}.tlog"
    truth = workdir / f"{scenario}-{seed}.truth.csv"
    simulate_to_files(SimConfig(scenario, seed=seed, duration_s=duration,
                                perturbation=perturbation, perturb_by=perturb_by), tlog, truth)
    return evaluate(tlog, truth, profile, seed=seed, estimator=estimator)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="vsqp-transition")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--perturbation", type=float, default=0.15)
    ap.add_argument("--perturb-by", choices=("coefficient", "term"), default="coefficient",
                    help="each coefficient its own factor (default), or one per force term")
    ap.add_argument("--profile", default="vsqp", help="vehicle profile (default vsqp)")
    ap.add_argument("--estimator", default="force-model",
                    help="estimator variant (default force-model)")
    ap.add_argument("--keep", type=Path, help="directory to keep the tlogs and truth CSVs in")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        wd = args.keep or Path(tmp)
        wd.mkdir(parents=True, exist_ok=True)
        print(f"{args.scenario}, perturbation +-{100 * args.perturbation:g} % by "
              f"{args.perturb_by}, estimator "
              f"{args.estimator}, profile {args.profile}; RMS (mean) of airspeed error [m/s],"
              " valid outputs")
        print(f"{'seed':>4}  " + "  ".join(f"{p:>16}" for p in (*PHASES, "overall"))
              + f"  {'all outputs':>11}")
        ok = True
        for seed in args.seeds:
            acc = run_seed(args.scenario, seed, wd, args.duration, args.perturbation,
                           args.profile, args.estimator, args.perturb_by)
            cells = [f"{acc.rms[p]:6.2f} ({acc.mean[p]:+5.2f})".rjust(16)
                     for p in (*PHASES, "overall")]
            print(f"{seed:>4}  " + "  ".join(cells) + f"  {acc.rms_all_outputs:11.2f}")
            ok &= acc.rms["overall"] <= TARGET_OVERALL_MPS
            ok &= not acc.rms["forward"] > TARGET_FORWARD_MPS
        if (args.scenario, args.profile) != ("vsqp-transition", "vsqp"):
            return 0  # the targets are for the VSQP flight only
        print(f"target: overall <= {TARGET_OVERALL_MPS} m/s, forward <= {TARGET_FORWARD_MPS} m/s:"
              f" {'met' if ok else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
