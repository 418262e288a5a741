"""``synthair run``: the companion daemon (service/daemon.py).

    synthair run [--config FILE] [--mavlink URL]... [--profile NAME_OR_FILE]
                 [--estimator NAME] [--vehicle-id ID] [--zenoh-listen EP]...
                 [--zenoh-connect EP]... [--no-zenoh] [--record CSV] [--events JSONL]
                 [--duration S] [--log-level LEVEL]

The flags override the config file, so the service starts with no file at all
(link ``udpin:127.0.0.1:14550``, profile ``kinematic``; Zenoh on loopback if the
``zenoh`` package is installed). ``--mavlink`` given once or more replaces the file's
``[mavlink] links``. Logs go to stderr with a syslog ``<N>`` level prefix (journald).
SIGTERM/SIGINT stop cleanly (``STOPPING=1`` to systemd). Exit 2 on a bad config or
flag, naming the field; 1 if a link cannot be opened (port in use).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from pathlib import Path

from synthair_companion.cli import UsageError, check_output
from synthair_companion.service.signals import on_stop_signals
from synthair_companion.settings.profile import ESTIMATORS, format_validation_error, load_profile
from synthair_companion.settings.service import ServiceConfig, check_run_files, load_service


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help="service config TOML (or a vehicle profile)")
    p.add_argument("--mavlink", action="append", metavar="URL",
                   help="link URL (udpin:HOST:PORT, udpout:, tcp:, tcpin:, serial:DEV:BAUD); "
                   "repeat for several (the first is the autopilot's); default "
                   "udpin:127.0.0.1:14550 (a wildcard address such as 0.0.0.0 is logged "
                   "as a warning: any host may then speak for the autopilot)")
    p.add_argument("--profile", help="shipped profile name or TOML path (default kinematic)")
    p.add_argument("--estimator", choices=ESTIMATORS, help="estimator variant")
    p.add_argument("--vehicle-id", help="vehicle id for Zenoh keys")
    p.add_argument("--zenoh-listen", action="append", metavar="EP",
                   help="zenoh listen endpoint (e.g. tcp/127.0.0.1:7447); repeatable")
    p.add_argument("--zenoh-connect", action="append", metavar="EP",
                   help="zenoh connect endpoint; repeatable")
    p.add_argument("--no-zenoh", action="store_true", help="do not publish on Zenoh")
    p.add_argument("--record", type=Path, metavar="CSV",
                   help="debug: write every filter step (the columns of synthair process)")
    p.add_argument("--events", type=Path, metavar="JSONL", help="write fault events (JSONL)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--log-level", default="info",
                   choices=["debug", "info", "notice", "warning", "error"])


def build_config(args: argparse.Namespace) -> tuple:
    """(profile, ServiceConfig) from the file and the flags; UsageError when invalid."""
    from pydantic import ValidationError

    try:
        # defaults <- file <- SYNTHAIR_* environment <- flags
        loaded = load_service(args.config)
        cfg, from_file = loaded.config, args.config is not None
        profile = loaded.profile if from_file else None
        data = cfg.model_dump()
        if args.mavlink:
            data["mavlink"]["links"] = list(args.mavlink)
        if args.profile:
            data["profile"] = args.profile
        if args.estimator:
            data["estimator"] = args.estimator
        if args.vehicle_id:
            data["vehicle_id"] = args.vehicle_id
        z = data["zenoh"]
        if args.zenoh_listen:
            z["listen"] = list(args.zenoh_listen)
        if args.zenoh_connect:
            z["connect"] = list(args.zenoh_connect)
        if args.no_zenoh:
            z["enabled"] = False
        try:
            cfg = ServiceConfig.model_validate(data)
        except ValidationError as exc:
            raise ValueError(format_validation_error(exc)) from exc
        if profile is None or args.profile:
            base = args.config.parent if (from_file and not args.profile) else None
            profile = cfg.load_profile(base) if base else load_profile(cfg.profile)
        profile.estimator_name(args.estimator or cfg.estimator)
        check_run_files(cfg)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0 s, got {args.duration}")
    return profile, cfg


def setup_logging(level: str) -> None:
    from synthair_companion.service.alerts import NOTICE, JournalFormatter

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JournalFormatter("%(message)s"))
    lvl = {"notice": NOTICE}.get(level, getattr(logging, level.upper(), logging.INFO))
    # "synthair.*" (daemon, links) and module loggers "synthair_companion.*" (zenoh)
    for name in ("synthair", "synthair_companion"):
        lg = logging.getLogger(name)
        lg.handlers[:] = [handler]
        lg.propagate = False
        lg.setLevel(lvl)


def run(args: argparse.Namespace) -> int:
    profile, cfg = build_config(args)
    # the outputs are written as the daemon runs (not whole at the end): checked now
    if args.record is not None:
        check_output(args.record, "--record")
    if args.events is not None:
        check_output(args.events, "--events", [args.record] if args.record else [])
    setup_logging(args.log_level)
    from synthair_companion.service.daemon import Daemon, open_events, open_record

    async def main() -> int:
        record = open_record(args.record)
        events = open_events(args.events)
        stop = asyncio.Event()
        # installed before anything starts: a SIGTERM during start-up is clean too
        with on_stop_signals(stop.set):
            try:
                daemon = Daemon(profile, cfg, estimator=args.estimator, record=record,
                                events_out=events)
                try:
                    await daemon.start()
                except OSError as exc:
                    print(f"synthair run: error: cannot open the links: {exc}",
                          file=sys.stderr)
                    await daemon.close()
                    return 1
                try:
                    await daemon.run(stop, args.duration)
                finally:
                    await daemon.close()
                return 0
            finally:
                for fh in (record, events):
                    if fh is not None:
                        fh.close()

    return asyncio.run(main())
