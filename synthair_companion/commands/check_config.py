"""``synthair check-config``: validate a configuration and show the effective settings.

    synthair check-config FILE [--changed]

Loads FILE (a service config or a vehicle profile) with the SYNTHAIR_* environment
overrides, exactly as ``synthair run`` does, checks what ``run`` reads at start
(``settings.service.check_run_files``: the signing key), and prints every effective
setting with where it came from: ``default``, ``file`` or ``environment``. Exit 2 with
the field and the reason when the configuration is invalid.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from synthair_companion.cli import UsageError
from synthair_companion.settings.service import (
    ENV_NESTED_DELIMITER,
    ENV_PREFIX,
    check_run_files,
    flatten,
    load_service,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, nargs="?",
                   help="service config or vehicle profile TOML (omit: defaults + environment)")
    p.add_argument("--changed", action="store_true",
                   help="only the settings that are not at their default")


def run(args: argparse.Namespace) -> int:
    if args.file is not None and not args.file.is_file():
        raise UsageError(f"{args.file}: no such file")
    try:
        loaded = load_service(args.file)
        estimator = loaded.profile.estimator_name(loaded.config.estimator)
        check_run_files(loaded.config)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    cfg, prof = loaded.config, loaded.profile
    print(f"{args.file or '(no file)'}: valid")
    zenoh = ("on " + ", ".join(cfg.zenoh.listen or cfg.zenoh.connect)
             if cfg.zenoh.enabled else "off")
    print(f"  vehicle profile {prof.vehicle.name!r} ({prof.vehicle.kind}), estimator "
          f"{estimator!r}, links {', '.join(cfg.mavlink.links)}, zenoh {zenoh}")
    print(f"  environment overrides: {ENV_PREFIX}<SECTION>{ENV_NESTED_DELIMITER}<KEY>=value")
    flat = flatten(cfg.model_dump(mode="json"))
    width = max(len(k) for k in flat)
    for key in sorted(flat):
        src = loaded.sources.get(key, "default")
        if args.changed and src == "default":
            continue
        print(f"  {key:<{width}} = {json.dumps(flat[key])}   ({src})")
    return 0
