"""``synthair demo``: the whole product on a simulated flight (issue 7).

    synthair demo [--scenario NAME] [--speed X] [--fault KIND@T[:PARAM][/DUR]]... [--no-fault]
                  [--seed N] [--duration S] [--out DIR] [--port PORT] [--no-zenoh]
                  [--config FILE]

The built-in simulator streams the flight as a live autopilot on UDP loopback; the
daemon runs against it as ``synthair run`` would (same configuration builder: MAVLink
in and out, Zenoh on loopback); a ground station on a second MAVLink link and a Zenoh
subscriber listen. A status line shows the flight live; the summary at the end gives
the per-phase RMS error against the simulator's truth, the detection time of each
injected fault, the STATUSTEXTs received, the Zenoh sample count and the plot's path.
Ctrl-C stops early and still prints the summary of what was flown (exit 130).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import socket
import sys
import time
from pathlib import Path

from synthair_companion.cli import UsageError
from synthair_companion.service.signals import STOP_SIGNALS, on_stop_signals

#: The default flight: VSQP hover, transition, forward flight in 6 m/s wind with
#: moderate turbulence (forward flight from about 70 s to 212 s).
DEFAULT_SCENARIO = "vsqp-transition"
#: A pitot blockage building up in forward flight (the reading falls 2.5 m/s per
#: second for 30 s), then clearing: detection, the switch to the synthetic airspeed
#: and the recovery are all in the flight.
DEFAULT_FAULT = "pitot-ramp@120:-2.5/30"
#: 300 s of flight at 6x: about 50 s, about a minute with start-up and the plot.
DEFAULT_SPEED = 6.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The demo's flags."""
    from synthair_companion.sim.scenarios import SCENARIOS

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = (f"default: --scenario {DEFAULT_SCENARIO} --speed {DEFAULT_SPEED:g} "
                f"--fault {DEFAULT_FAULT}\noutputs in --out: demo.png, summary.json, "
                "truth.csv, estimate.csv, events.jsonl, daemon.log\n"
                "fault kinds: see `synthair sim --help`")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help="simulated flight, one of: " + ", ".join(SCENARIOS))
    p.add_argument("--speed", type=float, default=DEFAULT_SPEED,
                   help=f"speed-up over real time (default {DEFAULT_SPEED:g})")
    p.add_argument("--fault", action="append", default=None, metavar="KIND@T[:PARAM]",
                   help=f"inject a fault (repeatable; default {DEFAULT_FAULT})")
    p.add_argument("--no-fault", action="store_true", help="a healthy flight")
    p.add_argument("--seed", type=int, default=1, help="simulator random seed (default 1)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="flight duration [s] (scenario default; vsqp-transition 300 s)")
    p.add_argument("--out", type=Path, default=Path("out/demo"), metavar="DIR",
                   help="output directory (default out/demo)")
    p.add_argument("--port", type=int, help="UDP port of the daemon's link (default: a free one)")
    p.add_argument("--no-zenoh", action="store_true", help="no Zenoh publisher/subscriber")
    p.add_argument("--config", type=Path, metavar="FILE",
                   help="service config for the daemon (links and Zenoh endpoints are "
                   "replaced by the demo's loopback ones; default: the service defaults with "
                   "the scenario vehicle's shipped profile, as `synthair run --profile vsqp`)")


def _setup(args: argparse.Namespace):
    """Validate the flags, build the simulator and the daemon configuration."""
    from synthair_companion.commands.run import build_config
    from synthair_companion.demo.runner import DemoSetup, free_port
    from synthair_companion.sim.config import SimConfig
    from synthair_companion.sim.faults_adapter import parse_fault
    from synthair_companion.sim.scenarios import PROFILE_OF, SCENARIOS, build_scenario

    if args.scenario not in SCENARIOS:
        raise UsageError(f"unknown scenario {args.scenario!r} (choose from "
                         f"{', '.join(SCENARIOS)})")
    if not (math.isfinite(args.speed) and args.speed > 0):
        raise UsageError(f"--speed must be > 0, got {args.speed:g}")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0 s, got {args.duration:g}")
    if args.port is not None and not 0 < args.port < 65536:
        raise UsageError(f"--port {args.port}: out of range 1-65535")
    if args.no_fault and args.fault:
        raise UsageError("--no-fault and --fault exclude each other")
    texts = [] if args.no_fault else (args.fault or [DEFAULT_FAULT])
    faults = []
    for f in texts:
        try:
            faults.append(parse_fault(f))
        except ValueError as exc:
            raise UsageError(f"--fault {f}: {exc}") from None
    if args.config is not None and not args.config.is_file():
        raise UsageError(f"--config {args.config}: no such file")
    scenario = build_scenario(args.scenario, args.duration)
    vehicle = scenario.vehicle
    config = args.config
    port = args.port or free_port()
    gcs_port = free_port()
    zport = None if args.no_zenoh else free_port(socket.SOCK_STREAM)
    ns = argparse.Namespace(
        config=config, mavlink=[f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{gcs_port}"],
        profile=None if config is not None else PROFILE_OF[vehicle], estimator=None,
        vehicle_id=None if config is not None else "demo",
        zenoh_listen=None if zport is None else [f"tcp/127.0.0.1:{zport}"],
        zenoh_connect=None, no_zenoh=args.no_zenoh, duration=None)
    profile, service = build_config(ns)
    # the demo's own loopback wiring, whatever the file says: no mirroring (the ground
    # station gets our messages, not the autopilot's), Zenoh peers on loopback only
    data = service.model_dump()
    data["mavlink"]["mirror"] = False
    if zport is not None:
        data["zenoh"].update({"mode": "peer", "connect": [], "multicast_scouting": False,
                              "gossip_scouting": False})
    service = type(service).model_validate(data)
    sim_cfg = SimConfig(args.scenario, seed=args.seed, duration_s=args.duration, faults=faults)
    gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        gcs_sock.bind(("127.0.0.1", gcs_port))
    except OSError:
        gcs_sock.close()
        raise
    gcs_sock.setblocking(False)
    return DemoSetup(sim_cfg, profile, service, port, gcs_sock, args.speed, args.out,
                     None if zport is None else f"tcp/127.0.0.1:{zport}"), faults, config, \
        float(scenario.default_duration_s)


def run(args: argparse.Namespace) -> int:
    """Run the demo; 0 done, 130 interrupted (summary printed either way), 1 failure."""
    from synthair_companion.demo.runner import DemoError, log_to_file, run_demo
    from synthair_companion.demo.status import LEGEND, StatusLine
    from synthair_companion.demo.summary import compute, format_summary, make_plot

    t_wall0 = time.monotonic()
    setup, faults, config, duration = _setup(args)
    out: Path = setup.out_dir
    status = StatusLine()
    fault_txt = ", ".join(str(f) for f in faults) or "none"
    print(f"synthair demo: {setup.sim_cfg.scenario} (seed {setup.sim_cfg.seed}) streamed live "
          f"on udp 127.0.0.1:{setup.port} at {setup.speed:g}x; fault: {fault_txt}\n"
          f"  daemon: profile {setup.profile.vehicle.name!r}"
          + (f", config {config}" if config else "")
          + (f", Zenoh on {setup.zenoh_endpoint}" if setup.zenoh_endpoint else ", no Zenoh")
          + f"; a ground station on udp 127.0.0.1:{setup.gcs_sock.getsockname()[1]}"
          f"\n  log in {out / 'daemon.log'}; Ctrl-C stops early\n{LEGEND}", file=sys.stderr,
          flush=True)
    for f in faults:
        if f.t_start_s >= duration:
            print(f"synthair demo: warning: fault {f} starts after the flight's end "
                  f"({duration:g} s)", file=sys.stderr)

    async def main():
        stop = asyncio.Event()
        aio = asyncio.get_running_loop()

        def on_signal() -> None:
            if stop.is_set():  # a second Ctrl-C: the default handler (KeyboardInterrupt)
                for s in STOP_SIGNALS:
                    with contextlib.suppress(Exception):
                        aio.remove_signal_handler(s)
            stop.set()

        with on_stop_signals(on_signal):
            return await run_demo(setup, stop, status)

    out.mkdir(parents=True, exist_ok=True)
    try:
        with log_to_file(out / "daemon.log"):
            demo_run = asyncio.run(main())
    except DemoError as exc:
        status.finish()
        print(f"synthair demo: error: {exc}", file=sys.stderr)
        return 1
    finally:
        setup.gcs_sock.close()
    t0 = setup.sim_cfg.t0_epoch
    summary = compute(demo_run, faults, t0)
    if setup.zenoh_endpoint is None:
        summary["zenoh"]["off"] = True
    png = out / "demo.png"
    try:
        title = (f"synthair demo: {setup.sim_cfg.scenario}, seed {setup.sim_cfg.seed}, "
                 f"fault {fault_txt}")
        plotted = make_plot(demo_run, png, setup.service.monitors.pitot, title, t0)
    except Exception as exc:  # matplotlib missing or broken: the numbers still print
        print(f"synthair demo: plot not written: {exc}", file=sys.stderr)
        plotted = None
    summary["plot"] = None if plotted is None else str(plotted)
    wall = time.monotonic() - t_wall0
    summary["wall_s"] = wall
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    files = {"plot": plotted, "summary": out / "summary.json", "truth": out / "truth.csv",
             "estimate": out / "estimate.csv", "events": out / "events.jsonl",
             "daemon log": out / "daemon.log"}
    print(format_summary(summary, files, wall, setup.speed), flush=True)
    return 130 if demo_run.interrupted else 0
