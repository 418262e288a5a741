"""TOML output for profiles and config snippets: tomli-w (tomllib only reads) behind a
comment header."""

from __future__ import annotations

import tomli_w


def _without_none(v):
    """TOML has no null: a None setting is left out (it keeps its default on reading)."""
    if isinstance(v, dict):
        return {k: _without_none(x) for k, x in v.items() if x is not None}
    if isinstance(v, list | tuple):
        return [_without_none(x) for x in v]
    return v


def dumps(data: dict, header: str = "") -> str:
    """``data`` as TOML, after ``header`` as comment lines."""
    head = "".join(("# " + line if line else "#") + "\n" for line in header.splitlines())
    return head + ("\n" if head else "") + tomli_w.dumps(_without_none(data))
