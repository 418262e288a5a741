"""``synthair schema [--out DIR] [--topic NAME]``

Prints the JSON Schema of each Zenoh payload (``airdata``, ``events``, ``health``,
``state``) as one JSON object keyed by the key suffix, so consumers can generate types.
With ``--out DIR`` writes ``DIR/<name>.schema.json`` for each and prints the paths.
Never imports zenoh.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from synthair_companion.cli import UsageError
from synthair_companion.outputs.payloads import PAYLOADS, SCHEMA_VERSION, json_schemas


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="write DIR/<name>.schema.json instead of printing")
    parser.add_argument("--topic", action="append", choices=sorted(PAYLOADS), default=None,
                        help="only this payload (repeatable; default all)")


def run(args: argparse.Namespace) -> int:
    schemas = json_schemas()
    if args.topic:
        schemas = {k: v for k, v in schemas.items() if k in args.topic}
    for name, sch in schemas.items():
        sch.setdefault("$id", f"synthair/{name}/v{SCHEMA_VERSION}")
    if args.out is None:
        print(json.dumps(schemas, indent=2))
        return 0
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, sch in schemas.items():
            path = out / f"{name}.schema.json"
            path.write_text(json.dumps(sch, indent=2) + "\n")
            print(path)
    except OSError as exc:
        raise UsageError(f"--out {out}: {exc}") from exc
    return 0
