"""``synthair fit``: identify the force model from a flight with a healthy pitot.

    synthair fit LOG.tlog --profile NAME_OR_FILE --out PROFILE.toml [--start S] [--end S]
                 [--prior P] [--block S] [--hold-out-every N] [--force] [--quiet]

The template profile says which components the vehicle has, its input mapping and the
starting coefficients; the fitted profile written to --out can be passed to
``--config`` / ``--profile`` of every command. The method is ``fitting``'s docstring;
the recipe is docs/identify-your-airframe.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from synthair_companion.cli import UsageError, check_output, output_file, unusable_log
from synthair_companion.fitting import (
    DEFAULT_PRIOR,
    MIN_FIT_AIRSPEED_MPS,
    FitRefused,
    fit,
    load_samples,
)
from synthair_companion.settings.profile import load_profile
from synthair_companion.settings.toml_write import dumps

EPILOG = """\
The filter is run over the log once per trial set of coefficients (about 5-20 runs
per coefficient); progress goes to stderr. Every --hold-out-every'th block of --block
seconds is left out of the fit and scored at the end. The profile is not written
(exit 1) when the fitted model is worse than the template there, unless --force.

example:
  synthair fit flight1.tlog --profile vsqp --out my-vsqp.toml
  synthair evaluate flight2.tlog --profile my-vsqp.toml --report report/
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = EPILOG
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("log", type=Path, help="tlog of a flight with a healthy pitot")
    p.add_argument("--profile", required=True,
                   help="template profile (name or TOML path): components, inputs, and "
                   "the coefficients to start from")
    p.add_argument("--out", type=Path, required=True, help="fitted profile TOML to write")
    p.add_argument("--start", type=float, help="seconds from the log's first record")
    p.add_argument("--end", type=float, help="seconds from the log's first record")
    p.add_argument("--prior", type=float, default=DEFAULT_PRIOR,
                   help="how far from the template a coefficient is expected to be, as a "
                   f"1-sigma fraction (default {DEFAULT_PRIOR:g}; 0.5 for a template of "
                   "another airframe)")
    p.add_argument("--block", type=float, default=30.0,
                   help="length of the blocks the flight is cut into [s] (default 30)")
    p.add_argument("--hold-out-every", type=int, default=4, metavar="N",
                   help="leave every N-th block out of the fit, to validate on (default 4; "
                   "0: none, then check the profile with `synthair evaluate` on another "
                   "part or flight)")
    p.add_argument("--force", action="store_true",
                   help="write the profile even if it is worse than the template on the "
                   "held-out blocks")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def run(args: argparse.Namespace) -> int:
    if not args.log.is_file():
        raise UsageError(f"{args.log}: no such file")
    if not args.prior > 0:
        raise UsageError(f"--prior must be > 0, got {args.prior:g}")
    if not args.block > 0:
        raise UsageError(f"--block must be > 0 s, got {args.block:g}")
    if args.hold_out_every == 1 or args.hold_out_every < 0:
        raise UsageError(f"--hold-out-every must be 0 (none) or >= 2, got "
                         f"{args.hold_out_every}")
    check_output(args.out, "--out", [args.log])
    try:
        template = load_profile(args.profile)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    if template.model is None:
        raise UsageError(f"--profile {args.profile}: the profile has no [model] section "
                         "to fit")

    def progress(msg: str) -> None:
        if not args.quiet:
            print(f"  {msg}", file=sys.stderr, flush=True)

    samples, stats = load_samples(args.log, template, args.start, args.end)
    if not samples:
        raise unusable_log(args.log, stats.records, args.start is not None
                           or args.end is not None)
    print(f"synthair fit: {args.log.name}, template {template.vehicle.name!r}, prior "
          f"{args.prior:g}")
    try:
        res = fit(samples, template, args.prior, args.block, args.hold_out_every, progress)
    except FitRefused as exc:
        raise UsageError(f"{args.log}: cannot fit: {exc}") from exc
    print(f"  {res.fit_s:.0f} s fitted on (pitot above {MIN_FIT_AIRSPEED_MPS:g} m/s; "
          f"{res.n_eff:.0f} independent samples) and {res.hover_s:.0f} s of hover, "
          f"{res.held_s:.0f} s held out, "
          f"{res.runs} filter runs")
    for line in res.lines():
        print("  " + line)
    part = "held-out blocks" if res.scored == "held" else "fitted part (nothing held out)"
    score = res.rms[res.scored]
    if not res.beats_template and not args.force:
        print(f"synthair fit: the fitted model is worse than the template on the {part} "
              f"({score['fitted']:.3f} vs {score['template']:.3f} m/s): {args.out} not "
              "written (--force writes it)", file=sys.stderr)
        return 1
    fitted = res.profile
    if res.beats_kinematic:
        fitted = fitted.model_copy(update={"default_estimator": "force-model"})
        why = f"force-model: it beats the kinematic estimator on the {part}"
    else:
        why = (f"{fitted.estimator_name(None)}, the template's: the kinematic estimator is "
               f"better on the {part}")
    header = (f"Profile {template.vehicle.name!r} with force-model coefficients identified by\n"
              f"`synthair fit` from {args.log.name} (prior {args.prior:g}; airspeed RMS on\n"
              f"the {part} {score['template']:.3f} -> {score['fitted']:.3f} m/s).")
    with output_file(args.out, "--out", inputs=[args.log]) as fh:
        fh.write(dumps(fitted.model_dump(exclude_none=True), header=header))
    print(f"  wrote {args.out} (default estimator {why})")
    return 0
