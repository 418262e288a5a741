"""Fault events: every detected/cleared transition (JSONL contract of design.md)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

#: Event kinds and the fault column each one drives.
KINDS = ("pitot_fault", "gnss_fault", "accel_fault", "rpm_fault", "skew_fault")
#: Stages (design.md, ``stage``): ``suspect`` warns and changes nothing (the fault
#: column, PITOT_FLT and the exclusions stay as they were); ``failed`` is the confirmed
#: fault with its action. A fault goes suspect -> failed -> cleared, suspect -> cleared,
#: or failed -> cleared; a ``cleared`` event carries the stage it ends.
SUSPECT, FAILED = "suspect", "failed"


def _clean(v):
    if isinstance(v, float):
        return round(v, 4) if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    return v


@dataclass(frozen=True)
class Event:
    t_s: float
    kind: str
    state: str  # "detected" | "cleared"
    criterion: str
    detail: dict = field(default_factory=dict)
    stage: str = FAILED  # SUSPECT | FAILED

    def to_dict(self) -> dict:
        return {"t_s": round(self.t_s, 6), "kind": self.kind, "state": self.state,
                "stage": self.stage, "criterion": self.criterion,
                "detail": _clean(self.detail)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), separators=(",", ":"))
