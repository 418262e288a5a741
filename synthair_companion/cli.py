"""``synthair`` command line. Each command lives in ``synthair_companion.commands.<name>``
and exposes ``add_arguments(parser)`` and ``run(args) -> int``; it is imported only
when invoked, so ``synthair --help`` is instant.

Exit codes (design.md): 0 success, 2 bad usage or invalid config/input (one-line
reason naming the field or file), 1 other failure.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

from synthair_companion import __version__

#: name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "process": ("process", "offline: run the pipeline over a tlog as fast as possible"),
    "sim": ("sim", "built-in simulator: write a tlog (+ truth CSV) or stream live"),
    "replay": ("replay", "replay a tlog over UDP/TCP with the original timing"),
    "inject": ("inject", "rewrite a recorded tlog with injected sensor faults"),
    "thresholds": ("thresholds", "calibrate detector thresholds from healthy flights"),
    "run": ("run", "the daemon: MAVLink in/out, estimator, monitors"),
    "schema": ("schema", "print the JSON Schema of each Zenoh payload"),
    "evaluate": ("evaluate", "metrics and plots for one flight (against truth or the pitot)"),
    "check-config": ("check_config", "validate a config and print the effective settings"),
    "fit": ("fit", "identify force-model coefficients from a flight with a healthy pitot"),
    "kernels": ("kernels", "how the hot kernels run here; --build compiles them ahead of time"),
    "demo": ("demo", "the whole product on a simulated flight: simulator + daemon + Zenoh, "
             "with an injected pitot fault"),
}


class UsageError(Exception):
    """Bad usage or invalid config/input: exit code 2 with a one-line reason."""


def _available() -> dict[str, tuple[str, str]]:
    out = {}
    for name, (mod, help_) in COMMANDS.items():
        if importlib.util.find_spec(f"synthair_companion.commands.{mod}") is not None:
            out[name] = (mod, help_)
    return out


def build_parser(load: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="synthair",
        description="Synthetic air data (airspeed and wind without the pitot) and pitot/"
        "sensor fault monitoring beside a drone autopilot.",
    )
    parser.add_argument("--version", action="version", version=f"synthair {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (mod, help_) in _available().items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == load:
            module = importlib.import_module(f"synthair_companion.commands.{mod}")
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    name = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(load=name if name in COMMANDS else None)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2 if name is not None else 0
    try:
        return int(args._run(args) or 0)
    except UsageError as exc:
        print(f"synthair {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into `head` and closed: not an error
        sys.stderr.close()
        return 0
