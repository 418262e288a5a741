"""A small TOML writer for profiles and config snippets (tomllib only reads)."""

from __future__ import annotations

import math


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError("TOML cannot hold a non-finite number here")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps(data: dict, header: str = "") -> str:
    """Tables become [sections]; dicts inside lists or of scalar-only small size inline."""
    out: list[str] = []
    if header:
        out.extend("# " + line if line else "#" for line in header.splitlines())
        out.append("")

    def table(prefix: str, d: dict) -> None:
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict) or _inline(prefix, k)}
        subs = {k: v for k, v in d.items() if k not in scalars}
        if prefix and (scalars or not subs):
            out.append(f"[{prefix}]")
        for k, v in scalars.items():
            if v is None:
                continue
            out.append(f"{k} = {_value(v)}")
        if scalars:
            out.append("")
        for k, v in subs.items():
            table(f"{prefix}.{k}" if prefix else k, v)

    table("", data)
    return "\n".join(out).rstrip() + "\n"


#: Channel sources are written inline, as in the shipped profiles.
_INLINE_KEYS = {"pusher_rpm", "hover_rpm", "skew_deg"}


def _inline(prefix: str, key: str) -> bool:
    return prefix == "inputs" and key in _INLINE_KEYS
