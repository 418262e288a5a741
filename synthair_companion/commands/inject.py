"""``synthair inject LOG.tlog --out OUT.tlog --fault KIND@T[:PARAM][/DUR] [--fault ...]
[--profile NAME]``

Rewrites a recorded tlog with injected sensor faults (valid CRCs, unchanged bytes
outside the fault windows) and prints what it changed. Fault kinds and laws:
:mod:`synthair_companion.faults`. ``--profile`` says which channels carry the pusher
and the hover-rotor RPM (the hover-rpm kinds need it).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from synthair_companion.cli import UsageError, check_output, output_file, unusable_log
from synthair_companion.faults import KINDS, parse_fault
from synthair_companion.faults.tlog_rewrite import rewrite_tlog
from synthair_companion.mavlink.tlog import scan_frames
from synthair_companion.settings.profile import load_profile


def add_arguments(parser: argparse.ArgumentParser) -> None:
    kinds = "; ".join(f"{k} ({v.param_doc})" for k, v in KINDS.items())
    parser.add_argument("log", metavar="LOG.tlog", help="the recorded tlog to rewrite")
    parser.add_argument("--out", required=True, metavar="OUT.tlog", help="where to write")
    parser.add_argument(
        "--fault", action="append", required=True, metavar="KIND@T[:PARAM][/DUR]",
        help="a fault, T and DUR in seconds from the first record (repeatable). "
        f"Kinds: {kinds}",
    )
    parser.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    parser.add_argument("--ratio", type=float, default=None,
                        help="pitot ratio (default: from the log's AIRSPEED_AUTOCAL or "
                        "ARSPD_RATIO, else 1.9936)")
    parser.add_argument("--skew-name", default="SKEW",
                        help="NAMED_VALUE_FLOAT name of the skew sensor (default SKEW)")
    parser.add_argument("--profile", default=None,
                        help="shipped profile name or TOML path whose [inputs] say which "
                        "channels carry the pusher and the hover-rotor RPM: rpm-* then act "
                        "on the pusher's only (without: on every ESC/RPM channel); needed "
                        "by hover-rpm-*")


def run(args: argparse.Namespace) -> int:
    src = Path(args.log)
    dst = Path(args.out)
    if not src.is_file():
        raise UsageError(f"{src}: no such file")
    check_output(dst, "--out", [src])
    if args.ratio is not None and not args.ratio > 0:
        raise UsageError(f"--ratio must be > 0, got {args.ratio}")
    try:
        faults = [parse_fault(f) for f in args.fault]
    except ValueError as exc:
        raise UsageError(f"--fault: {exc}") from None
    inputs = None
    if args.profile is not None:
        try:
            inputs = load_profile(args.profile).inputs
        except ValueError as exc:
            raise UsageError(f"--profile: {exc}") from None
    if inputs is None and any(f.target == "hover_rpm" for f in faults):
        raise UsageError("--fault: the hover-rpm kinds need --profile (which channels carry "
                         "the hover rotors' RPM)")
    buf = src.read_bytes()
    scan = scan_frames(buf)
    if not scan.records:
        raise unusable_log(src, 0)
    # fault times count from the first record (faults/tlog_rewrite.py): an onset at or
    # past the last one would change nothing
    span_s = (max(scan.us) - scan.us[0]) * 1e-6
    for text, f in zip(args.fault, faults, strict=True):
        if f.t_start_s >= span_s:
            raise UsageError(f"--fault {text}: onset {f.t_start_s:g} s is past the end of "
                             f"{src} ({span_s:.1f} s from its first record)")
    try:
        with output_file(dst, "--out", "wb", inputs=[src]) as fh:
            stats = rewrite_tlog(buf, fh, faults, seed=args.seed, ratio=args.ratio,
                                 skew_name=args.skew_name, inputs=inputs)
    except ValueError as exc:
        raise UsageError(f"--fault: {exc}") from None
    for f in faults:
        print(f"fault: {f.describe()}")
    print(stats.summary())
    if stats.signed_unchanged:
        print("note: signed MAVLink 2 frames cannot be re-packed without the key and were "
              "left unchanged")
    print(f"wrote {dst}")
    return 0
