"""``synthair thresholds``: calibrate the detectors' thresholds from healthy flights.

    synthair thresholds LOG... [--config FILE | --profile NAME]
                       [--false-alarm-per-hour P] --out FILE.toml

Runs the monitored pipeline over each healthy flight, collects the signals the pitot
and GNSS criteria judge (where they would judge), prints their distributions and
autocorrelation and the false-detection probability per flight hour (paper Eq. 39-40),
extrapolates the lift test's false-alarm rate from the upcrossings of its score (Rice's
formula, where the test was offered), and writes a TOML snippet with proposed
thresholds that ``--config`` accepts.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from synthair_companion.cli import UsageError, check_output, output_file, unusable_log
from synthair_companion.monitors.calibration import (
    SignalSeries,
    flight_hours,
    propose,
    rice_proposal,
)
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from synthair_companion.settings.service import ServiceConfig, load_config
from synthair_companion.settings.toml_write import dumps


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", type=Path, nargs="+", help="tlogs of healthy flights")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--config", type=Path, help="service config or vehicle profile TOML")
    g.add_argument("--profile", help="profile name or TOML path (default: kinematic)")
    p.add_argument("--false-alarm-per-hour", type=float, default=1e-3,
                   help="target false-detection probability per flight hour "
                        "(default 0.001 = 0.1 %%, the paper's)")
    p.add_argument("--out", type=Path, required=True, help="TOML snippet to write")


def _collect(log: Path, profile, service: ServiceConfig):
    mp = MonitoredPipeline(profile, service.estimator, service.monitors)
    steps = 0
    pm = mp.pitot
    res, der, gn, lift = SignalSeries(), SignalSeries(), SignalSeries(), SignalSeries()
    orig = pm.sample

    def sample(t_s, tas, syn, rx_s=None):
        ev = orig(t_s, tas, syn, rx_s)
        if (pm.suspended_reason is None and not pm.faulty and not pm.suspect
                and syn is not None):
            res.t.append(t_s)
            res.x.append(pm.res.value - (pm.cusum.baseline or 0.0))
            der.t.append(t_s)
            der.x.append(pm.res.derivative)
            score = pm.lift_score_sigma
            if score is not None:
                lift.t.append(t_s)
                lift.x.append(score)
        return ev

    pm.sample = sample

    def on_result(r):
        nonlocal steps
        steps += 1
        g = [r.innovations[k][0] for k in ("gnss_n", "gnss_e", "gnss_d") if k in r.innovations]
        if g and not mp.state["gnss_fault"]:
            gn.t.append(r.t_s)
            gn.x.append(mp.gnss.innov.sig.value)

    run = process_tlog(log, profile, service.estimator, pipeline=mp, on_result=on_result,
                       keep_results=False)
    if not steps:
        raise unusable_log(log, run.tlog.records)
    detections = [e for e in mp.events if e.state == "detected"]
    return res, der, gn, lift, detections


def run(args: argparse.Namespace) -> int:
    for log in args.logs:
        if not log.is_file():
            raise UsageError(f"{log}: no such file")
    if not 0 < args.false_alarm_per_hour < 1:
        raise UsageError("--false-alarm-per-hour must be between 0 and 1")
    check_output(args.out, "--out", args.logs)
    try:
        if args.config:
            profile, service = load_config(args.config)
        else:
            profile, service = load_profile(args.profile or "kinematic"), ServiceConfig()
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    res, der, gn, lift, det = [], [], [], [], []
    for log in args.logs:
        r, d, g, li, e = _collect(log, profile, service)
        res.append(r)
        der.append(d)
        gn.append(g)
        lift.append(li)
        det += [(log.name, x) for x in e]
    hours = flight_hours(res)
    if hours <= 0 or sum(len(s.x) for s in res) < 100:
        raise UsageError(f"{', '.join(map(str, args.logs))}: not enough judged pitot data "
                         "(in the air, converged, above the minimum airspeed)")
    pc = service.monitors.pitot
    gc = service.monitors.gnss
    target = args.false_alarm_per_hour
    props = [
        # an empirical (autocorrelated) proposal can only certify as much as the data
        # covers: it never goes below the current threshold
        propose("pitot residual (high)", res, pc.high.time_s, target, floor=pc.high.threshold),
        propose("pitot residual derivative", der, pc.derivative.time_s, target, floor=0.0),
        propose("GNSS innovation norm", gn, gc.high.time_s, target, floor=0.0),
    ]
    # the target is the failed stage's (the action): the lift test's failed level
    lp = rice_proposal("lift test joint score [healthy RMS]", lift, pc.lift.failed_k_sigma,
                       target)
    print(f"synthair thresholds: {len(args.logs)} flight(s), {hours * 60:.1f} judged minutes, "
          f"target {target:g} false detections per flight hour")
    if det:
        print("  note: the current settings raised detections on these 'healthy' flights:")
        for name, e in det[:10]:
            print(f"    {name}: {e.kind} ({e.criterion})")
    for p in props:
        print(f"  {p.name}: {p.samples} samples at {p.rate_hz:.1f} Hz, lag-1 autocorrelation "
              f"{p.autocorr_lag1:.2f}; |x| " + ", ".join(f"{k} {v:.2f}"
                                                       for k, v in p.percentiles.items()))
        ph = f", predicted {p.p_hour:.2g} per flight hour" if p.p_hour is not None else ""
        print(f"    proposed: {p.threshold:.3g} for {p.time_s:g} s ({p.method}{ph})")
        if p.note:
            print(f"    {p.note}")
    if not lp.hours:
        print(f"  {lp.name}: the lift test was not offered on these flights")
    elif lp.proposed is None:
        print(f"  {lp.name}: {lp.hours * 60:.1f} min offered; {lp.note}")
    else:
        lo_r, hi_r = lp.rates
        print(f"  {lp.name}: {lp.hours * 60:.1f} min offered")
        print(f"    predicted {lo_r:.2g}-{hi_r:.2g} false alarms per flight hour at the current "
              f"failed_k_sigma {lp.current:g}; {lp.proposed_low:.2f}-{lp.proposed:.2f} for the "
              f"target; proposed {max(lp.proposed, lp.current):.2f} (the largest, and never "
              "below the current)")
        print(f"    {lp.note}")
    snippet = {"monitors": {
        "pitot": {
            "high": {"threshold": round(props[0].threshold, 3), "time_s": pc.high.time_s},
            "derivative": {"threshold": round(props[1].threshold, 3),
                           "time_s": pc.derivative.time_s},
        },
        "gnss": {"high": {"threshold": round(props[2].threshold, 3), "time_s": gc.high.time_s}},
    }}
    if lp.proposed is not None:
        snippet["monitors"]["pitot"]["lift"] = {
            "failed_k_sigma": round(max(lp.proposed, lp.current), 3)}
    header = (f"Proposed by `synthair thresholds` from {len(args.logs)} healthy flight(s) "
              f"({hours * 60:.1f} judged minutes) for {target:g} false detections per flight "
              "hour.\nPass it with --config (a service config may include these tables).")
    if not all(math.isfinite(p.threshold) for p in props):
        raise UsageError("could not compute thresholds from this data")
    with output_file(args.out, "--out", inputs=args.logs) as fh:
        fh.write(dumps(snippet, header=header))
    print(f"  wrote {args.out}")
    return 0
