"""``synthair process``: the pipeline over a tlog, as fast as possible.

    synthair process LOG.tlog [--config FILE | --profile NAME] [--estimator NAME]
                     --out OUT.csv [--events OUT.jsonl] [--start S] [--end S]

Prints a summary at the end: steps, flight time covered, the RMS error of the
synthetic airspeed against the pitot and, side by side on the same window,
ArduPilot's own synthetic airspeed |v_gps - wind| from its WIND messages.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from array import array
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from synthair_companion.cli import UsageError, check_output, output_file, unusable_log
from synthair_companion.evaluation.metrics import error_stats
from synthair_companion.monitors.config import MonitorsSection
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.outputs.csv_writer import CsvWriter
from synthair_companion.settings.profile import ESTIMATORS, Profile, load_profile


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path, help="MAVLink telemetry log (.tlog)")
    p.add_argument("--out", type=Path, required=True, help="output CSV, one row per step")
    p.add_argument("--events", type=Path, help="output JSONL of fault events")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--config", type=Path, help="service config or vehicle profile TOML file")
    g.add_argument("--profile", default=None,
                   help="shipped profile name (vsqp, quadplane, fixedwing, kinematic) or "
                   "TOML path; default: kinematic")
    p.add_argument("--estimator", choices=ESTIMATORS,
                   help="estimator variant (default: the profile's)")
    p.add_argument("--start", type=float, help="seconds from the log's first record")
    p.add_argument("--end", type=float, help="seconds from the log's first record")
    p.add_argument("--quiet", action="store_true", help="no progress and no summary")


def _load(args) -> tuple[Profile, str | None, MonitorsSection]:
    """The profile, the configured estimator (None: the profile's) and the monitors'
    settings. A service config is read only when given: with a profile alone the
    service's defaults apply (``ServiceConfig().estimator`` None, ``.monitors`` the
    defaults; tests/unit/test_config.py holds the two equal), and its models, a
    tenth of this command's start, are not built."""
    try:
        if args.config is not None:
            from synthair_companion.settings.service import load_config

            profile, service = load_config(args.config)
            return profile, service.estimator, service.monitors
        return load_profile(args.profile or "kinematic"), None, MonitorsSection()
    except ValueError as exc:
        raise UsageError(str(exc)) from exc


class _Progress:
    """A progress line on stderr at most twice a second (wall clock: this is the edge)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.last = time.monotonic()
        self.t0 = None
        self.steps = 0

    def __call__(self, res) -> None:
        self.steps += 1
        if self.t0 is None:
            self.t0 = res.rx_s
        if not self.enabled or self.steps % 256:
            return
        now = time.monotonic()
        if now - self.last >= 0.5:
            self.last = now
            end = "\r" if sys.stderr.isatty() else "\n"
            print(f"  {self.steps} steps, {res.rx_s - self.t0:7.1f} s of flight", end=end,
                  file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    if not args.log.is_file():
        raise UsageError(f"{args.log}: no such file")
    check_output(args.out, "--out", [args.log])
    if args.events is not None:
        check_output(args.events, "--events", [args.log, args.out])
    profile, configured_estimator, monitors_cfg = _load(args)
    try:
        estimator = profile.estimator_name(args.estimator or configured_estimator)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    monitors = MonitoredPipeline(profile, estimator, monitors_cfg)
    progress = _Progress(not args.quiet)
    scores = Scores()
    wall0 = time.perf_counter()
    # both outputs are written whole or not at all (a log without a step leaves neither)
    with ExitStack() as outputs:
        fh = outputs.enter_context(output_file(args.out, "--out", inputs=[args.log]))
        events_fh = (outputs.enter_context(output_file(args.events, "--events",
                                                       inputs=[args.log]))
                     if args.events is not None else None)
        writer = CsvWriter(fh)

        def on_result(res):
            for ev in monitors.pop_events():
                if events_fh is not None:
                    events_fh.write(ev.to_json() + "\n")
            writer.write(res)
            progress(res)

        # the summary's numbers are gathered as the steps go: a long log is not kept
        run_ = process_tlog(args.log, profile, estimator, args.start, args.end, on_result,
                            keep_results=False, pipeline=monitors, on_reference=scores.add)
        if not scores.t:
            raise unusable_log(args.log, run_.tlog.records,
                               args.start is not None or args.end is not None)
        writer.flush()
        for ev in monitors.pop_events():
            if events_fh is not None:
                events_fh.write(ev.to_json() + "\n")
    wall = time.perf_counter() - wall0
    if not args.quiet:
        if sys.stderr.isatty():
            print(" " * 60, end="\r", file=sys.stderr)
        print(summary(run_, scores, profile, estimator, args, wall, monitors))
    return 0


class Scores:
    """What the summary needs of each step, kept as floats: record time, our airspeed,
    the pitot TAS (NaN without one), converging, and ArduPilot's |v_gps - wind| (NaN
    before its first WIND or without a 3-D fix)."""

    def __init__(self):
        self.t = array("d")
        self.ours = array("d")
        self.pitot = array("d")
        self.converging = array("b")
        self.ap = array("d")
        self.last = None

    def add(self, res, ref_wind, ground_velocity) -> None:
        self.t.append(res.rx_s)
        self.ours.append(res.airspeed_mps)
        p = res.pitot_tas_mps
        self.pitot.append(math.nan if p is None else p)
        self.converging.append(res.converging)
        ap = math.nan
        if ref_wind is not None and ground_velocity is not None:
            gn, ge, gd = ground_velocity
            if math.isfinite(gd):
                wn, we, wd = ref_wind
                ap = math.sqrt((gn - wn) ** 2 + (ge - we) ** 2 + (gd - wd) ** 2)
        self.ap.append(ap)
        self.last = res


def summary(run_, scores: Scores, profile, estimator, args, wall_s, monitors=None) -> str:
    lines = [f"synthair process: {args.log.name} with profile {profile.vehicle.name!r}, "
             f"estimator {estimator!r}"]
    st = run_.tlog
    lines.append(f"  log: {st.records} records, {st.bad_frames} bad frames skipped, "
                 f"{st.resyncs} resyncs")
    n = len(scores.t)  # at least one: run() refuses a log without a step
    t = np.frombuffer(scores.t, dtype=float) - run_.log_start_rx_s
    ours = np.frombuffer(scores.ours, dtype=float)
    pitot = np.frombuffer(scores.pitot, dtype=float)
    # Score from the end of quick convergence (filter start + quick_convergence_s).
    w = np.frombuffer(scores.converging, dtype=np.int8) == 0
    lines.append(f"  steps: {n} over {t[-1] - t[0]:.1f} s of flight "
                 f"(filter at {n / max(t[-1] - t[0], 1e-9):.1f} Hz), "
                 f"{wall_s:.2f} s wall, {n / max(wall_s, 1e-9):.0f} steps/s"
                 + (" (decoding in a second process)" if run_.parallel else ""))
    if w.any():
        lines.append(f"  scored window: {t[w][0]:.1f} s to {t[w][-1]:.1f} s after the log start "
                     f"(after {profile.filter.quick_convergence_s:.0f} s quick convergence)")
    if np.isfinite(pitot[w]).any():
        lines.append(f"  synthetic airspeed vs pitot TAS: {error_stats(ours[w], pitot[w])}")
        ap = np.frombuffer(scores.ap, dtype=float)
        m = w & np.isfinite(ap)
        if m.any():
            lines.append(f"  ArduPilot |v_gps - wind| vs pitot (same window): "
                         f"{error_stats(ap[m], pitot[m])}")
    else:
        lines.append("  no pitot in the log: no accuracy figure")
    wn, we, wd_ = scores.last.wind_ned_mps
    lines.append(f"  final wind: {math.hypot(wn, we):.1f} m/s from "
                 f"{(math.degrees(math.atan2(-we, -wn)) % 360):.0f} deg, vertical {wd_:+.2f} m/s")
    if monitors is not None:
        lines.extend("  " + s for s in monitors.summary_lines())
    return "\n".join(lines)
