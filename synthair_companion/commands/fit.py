"""``synthair fit``: identify force-model coefficients from a flight with a healthy pitot.

    synthair fit LOG.tlog --profile NAME_OR_FILE --out PROFILE.toml [--start S] [--end S]

The template profile says which components the vehicle has (and its input mapping);
the fitted profile written to --out can be passed to ``--config`` / ``--profile``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from synthair_companion.cli import UsageError, check_output, output_file, unusable_log
from synthair_companion.fitting import collect, fit
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from synthair_companion.settings.toml_write import dumps


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path, help="tlog of a flight with a healthy pitot")
    p.add_argument("--profile", required=True,
                   help="template profile (name or TOML path) with the components to fit")
    p.add_argument("--out", type=Path, required=True, help="fitted profile TOML to write")
    p.add_argument("--start", type=float, help="seconds from the log's first record")
    p.add_argument("--end", type=float, help="seconds from the log's first record")


def run(args: argparse.Namespace) -> int:
    if not args.log.is_file():
        raise UsageError(f"{args.log}: no such file")
    check_output(args.out, "--out", [args.log])
    try:
        template = load_profile(args.profile)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    if template.model is None:
        raise UsageError(f"--profile {args.profile}: the profile has no [model] section "
                         "to fit")
    run_ = process_tlog(args.log, template, "kinematic", args.start, args.end)
    if not run_.results:
        raise unusable_log(args.log, run_.tlog.records,
                           args.start is not None or args.end is not None)
    try:
        data = collect(run_, template)
    except ValueError as exc:
        raise UsageError(f"{args.log}: {exc}") from exc
    try:
        fitted, report = fit(data, template)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    header = (f"Profile {template.vehicle.name!r} with force-model coefficients identified by\n"
              f"`synthair fit` from {args.log.name} ({report.rows} rows).")
    with output_file(args.out, "--out", inputs=[args.log]) as fh:
        fh.write(dumps(fitted.model_dump(exclude_none=True), header=header))
    print(f"synthair fit: {args.log.name}, template {template.vehicle.name!r}")
    for line in report.lines():
        print("  " + line)
    print(f"  wrote {args.out}")
    return 0
