"""``synthair evaluate``: metrics and plots for one flight.

    synthair evaluate LOG.tlog [--truth TRUTH.csv] [--config FILE | --profile NAME]
                      [--estimator NAME] [--start S] [--end S] --report DIR

Writes DIR/summary.txt (RMS per phase against the truth, or against the pitot when no
truth is given, and the fault events), DIR/events.jsonl and DIR/airdata.png.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from synthair_companion.cli import UsageError, check_output_dir, unusable_log
from synthair_companion.evaluation.metrics import error_stats
from synthair_companion.evaluation.report import phase_table, plot
from synthair_companion.evaluation.truth import read_truth
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import ESTIMATORS, load_profile
from synthair_companion.settings.service import ServiceConfig, load_config


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path)
    p.add_argument("--truth", type=Path, help="truth CSV (simulator or SITL)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--config", type=Path)
    g.add_argument("--profile", help="profile name or TOML path (default: kinematic)")
    p.add_argument("--estimator", choices=ESTIMATORS)
    p.add_argument("--start", type=float)
    p.add_argument("--end", type=float)
    p.add_argument("--report", type=Path, required=True, help="directory for the report")


def run(args: argparse.Namespace) -> int:
    if not args.log.is_file():
        raise UsageError(f"{args.log}: no such file")
    check_output_dir(args.report, "--report")
    try:
        if args.config:
            profile, service = load_config(args.config)
        else:
            profile, service = load_profile(args.profile or "kinematic"), ServiceConfig()
        truth = read_truth(args.truth) if args.truth else None
        estimator = profile.estimator_name(args.estimator or service.estimator)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    except OSError as exc:
        raise UsageError(f"{exc.filename}: {exc.strerror or exc}") from exc
    mp = MonitoredPipeline(profile, estimator, service.monitors)
    run_ = process_tlog(args.log, profile, estimator, args.start, args.end, pipeline=mp)
    if not run_.results:
        raise unusable_log(args.log, run_.tlog.records,
                           args.start is not None or args.end is not None)
    lines = [f"{args.log.name}: profile {profile.vehicle.name!r}, estimator {estimator!r}, "
             f"{len(run_.results)} steps"]
    if truth is not None:
        for name, st in phase_table(run_.results, truth).items():
            lines.append(f"  {name:>10}: {st}")
    else:
        est = np.array([r.airspeed_mps for r in run_.results if r.valid])
        pit = np.array([np.nan if r.pitot_tas_mps is None else r.pitot_tas_mps
                        for r in run_.results if r.valid])
        lines.append(f"  against the pitot (valid outputs): {error_stats(est, pit)}")
    lines.extend("  " + s for s in mp.summary_lines())
    args.report.mkdir(exist_ok=True)
    (args.report / "summary.txt").write_text("\n".join(lines) + "\n")
    with (args.report / "events.jsonl").open("w") as fh:
        for e in mp.events:
            fh.write(e.to_json() + "\n")
    png = plot(run_.results, mp.events, args.report / "airdata.png", truth,
               service.monitors.pitot, title=f"{args.log.name} ({estimator})",
               t0_s=run_.log_start_rx_s)
    print("\n".join(lines))
    print(f"  report: {args.report / 'summary.txt'}, {png}")
    return 0
