"""``synthair sim``: the built-in simulator and the JSBSim flights (issue 4).

    synthair sim SCENARIO --out LOG.tlog [--truth TRUTH.csv] [--fault KIND@T[:PARAM][/DUR]]...
                 [--seed N] [--airframe-seed N] [--duration S] [--udp URL] [--speed X]

Writes a tlog with ArduPilot's message set and a truth CSV, or (``--udp``) streams
the flight live like a SITL autopilot (``--out`` then records what was sent).
``jsbsim-*`` scenarios fly JSBSim's Cessna 172 (``sim/jsbsim_flight.py``) with the
same sensors, telemetry and truth.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from synthair_companion.cli import UsageError, check_output
from synthair_companion.sim.atmosphere import TURBULENCE_W20_MPS
from synthair_companion.sim.config import WIND_CHANGE_S, SimConfig
from synthair_companion.sim.engine import Simulation
from synthair_companion.sim.faults_adapter import fault_kinds_help, parse_fault
from synthair_companion.sim.jsbsim_flight import JsbsimFlight
from synthair_companion.sim.jsbsim_scenarios import (
    JSBSIM_SCENARIOS,
    is_jsbsim_scenario,
    jsbsim_scenario_help,
)
from synthair_companion.sim.scenarios import SCENARIOS, scenario_help
from synthair_companion.sim.vehicles import PERTURB_BY

#: Every scenario this command flies: the built-in simulator's, then JSBSim's.
ALL_SCENARIOS: tuple[str, ...] = (*SCENARIOS, *JSBSIM_SCENARIOS)

EPILOG = f"""scenarios:
{scenario_help()}
{jsbsim_scenario_help()}

fault kinds (--fault KIND@T[:PARAM][/DURATION], T seconds from the start of the flight;
repeatable):
{fault_kinds_help()}

examples:
  synthair sim vsqp-transition --out f.tlog --truth f.csv --fault pitot-drop@150
  synthair sim fixedwing-loiter --out f.tlog --duration 3600 --seed 7
  synthair sim jsbsim-loiter --out f.tlog --truth f.csv --seed 3 --duration 300
  synthair sim vsqp-hover-wind --udp udpout:127.0.0.1:14550 --speed 2
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = EPILOG
    p.add_argument("scenario", metavar="SCENARIO", help="one of: " + ", ".join(ALL_SCENARIOS))
    p.add_argument("--out", type=Path, help="output tlog (required without --udp)")
    p.add_argument("--truth", type=Path, help="output truth CSV (t_s, tas_true_mps, ...)")
    p.add_argument("--fault", action="append", default=[], metavar="KIND@T[:PARAM]",
                   help="inject a sensor fault (repeatable; kinds below)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--airframe-seed", type=int, metavar="N",
                   help="seed of the truth's perturbed coefficients alone (default: --seed); "
                   "one airframe seed with two --seed values is one airframe flown twice")
    p.add_argument("--duration", type=float, help="flight duration [s] (scenario default)")
    p.add_argument("--udp", metavar="URL", help="stream live: udpout:HOST:PORT or udpin:HOST:PORT")
    p.add_argument("--speed", type=float, default=1.0,
                   help="live speed-up (default 1 = real time; 0 = as fast as possible)")
    p.add_argument("--wind", type=float, help="steady wind at 50 m [m/s] (scenario default)")
    p.add_argument("--wind-from", type=float, help="wind direction it blows from [deg]")
    p.add_argument("--wind-change", metavar="T:SPEED:FROM",
                   help="the steady wind turns into SPEED m/s from FROM deg at T seconds, "
                   f"over {WIND_CHANGE_S:g} s (built-in scenarios; e.g. 60:6:180 while "
                   "hovering)")
    p.add_argument("--turbulence", choices=tuple(TURBULENCE_W20_MPS),
                   help="Dryden turbulence level (scenario default)")
    p.add_argument("--perturbation", type=float, default=0.15,
                   help="truth coefficients = nominal x (1 + U(-p, p)) (default 0.15; "
                   "built-in scenarios only: JSBSim's aircraft is its own truth)")
    p.add_argument("--perturb-by", choices=PERTURB_BY, default="coefficient",
                   help="coefficient: each force coefficient its own factor (default); "
                   "term: one factor per force term of the model, so no term is more "
                   "than p wrong anywhere")
    p.add_argument("--truth-wind", choices=("total", "mean"), default="total",
                   help="truth wind/airspeed: total = steady + turbulence (the true airspeed, "
                   "default) or mean = steady wind only (SITL truth convention)")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def _config(args) -> SimConfig:
    if args.scenario not in ALL_SCENARIOS:
        raise UsageError(f"unknown scenario {args.scenario!r} (choose from "
                         f"{', '.join(ALL_SCENARIOS)})")
    if args.out is None and args.udp is None:
        raise UsageError("--out LOG.tlog is required (or --udp URL to stream live)")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0 s, got {args.duration:g}")
    if not 0 <= args.perturbation < 1:
        raise UsageError("--perturbation must be in [0, 1)")
    if args.wind is not None and args.wind < 0:
        raise UsageError("--wind must be >= 0 m/s")
    change = None
    if args.wind_change is not None:
        try:
            change = tuple(float(x) for x in args.wind_change.split(":"))
        except ValueError:
            change = ()
        if len(change) != 3 or not change[0] >= 0 or not change[1] >= 0:
            raise UsageError(f"--wind-change {args.wind_change!r}: T:SPEED:FROM with T >= 0 s "
                             "and SPEED >= 0 m/s, e.g. 60:6:180")
        if is_jsbsim_scenario(args.scenario):
            raise UsageError("--wind-change: built-in scenarios only")
    faults = []
    for f in args.fault:
        try:
            faults.append(parse_fault(f))
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if args.out is not None:
        check_output(args.out, "--out")
    if args.truth is not None:
        check_output(args.truth, "--truth", [args.out] if args.out is not None else [])
    return SimConfig(args.scenario, seed=args.seed, duration_s=args.duration, faults=faults,
                     perturbation=args.perturbation, perturb_by=args.perturb_by,
                     airframe_seed=args.airframe_seed, wind_mps=args.wind, wind_change=change,
                     wind_from_deg=args.wind_from, turbulence=args.turbulence,
                     truth_wind=args.truth_wind)


def _simulation(cfg: SimConfig) -> Simulation | JsbsimFlight:
    """The flight of ``cfg.scenario``: JSBSim's for ``jsbsim-*``, else the built-in."""
    if is_jsbsim_scenario(cfg.scenario):
        try:
            return JsbsimFlight(cfg)
        except RuntimeError as exc:  # jsbsim missing or the aircraft would not load
            raise UsageError(str(exc)) from None
    return Simulation(cfg)


def run(args) -> int:
    cfg = _config(args)
    quiet = args.quiet
    t_wall = time.monotonic()
    if args.udp is not None:
        from synthair_companion.sim.live import parse_udp_url, run_live

        try:
            parse_udp_url(args.udp)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        sim = _simulation(cfg)
        truth_fh = None
        if args.truth is not None:
            from synthair_companion.sim.config import format_truth_row, truth_header

            truth_fh = open(args.truth, "w")
            truth_fh.write(truth_header() + "\n")
            sim.truth_sink = lambda row: truth_fh.write(format_truth_row(row) + "\n")
        if not quiet:
            print(f"synthair sim: {cfg.scenario} ({sim.duration_s:g} s) live on {args.udp} at "
                  f"{args.speed:g}x; Ctrl-C stops", file=sys.stderr)
        try:
            stats = run_live(sim, args.udp, args.speed, tlog_path=args.out)
        except KeyboardInterrupt:
            return 130
        except OSError as exc:
            raise UsageError(f"{args.udp}: {exc}") from None
        finally:
            if truth_fh is not None:
                truth_fh.close()
        if not quiet:
            print(f"synthair sim: sent {stats.frames_sent} frames, {stats.acks_sent} command "
                  f"acks, {stats.stream_requests} stream requests", file=sys.stderr)
        return 0

    from synthair_companion.sim.writer import simulate_to_files

    def progress(t: float, total: float) -> None:
        if not quiet:
            el = time.monotonic() - t_wall
            print(f"\rsynthair sim: {t:7.0f} / {total:.0f} s simulated ({el:5.1f} s)",
                  end="", file=sys.stderr, flush=True)

    summary = simulate_to_files(cfg, args.out, args.truth, progress=progress,
                                sim=_simulation(cfg))
    if not quiet:
        el = time.monotonic() - t_wall
        faults = ", ".join(summary.faults) or "none"
        print(f"\rsynthair sim: {cfg.scenario} seed {cfg.seed}: {summary.duration_s:g} s of "
              f"flight, {summary.frames} messages ({summary.bytes / 1e6:.1f} MB) to {args.out}"
              + (f", {summary.truth_rows} truth rows to {args.truth}" if args.truth else "")
              + f", faults: {faults} ({el:.1f} s)", file=sys.stderr)
    return 0
