"""Fault injection for the simulator, through the shared fault module when present.

The shared module (``synthair_companion.faults``: ``parse_fault`` and
``FaultInjector``) defines the fault kinds and their laws for simulated and recorded
streams alike. When its package ``__init__`` does not export them (yet), the minimal
implementation below is used, with the same ``KIND@T[:PARAM][/DURATION]`` syntax and
the same laws (see ``faults/transforms.py``), so simulated flights do not change when
the switch happens.

How the simulator applies them (``t`` = seconds from the start of the flight):

* pitot kinds act on the pitot airspeed stream (EAS, m/s, sampled at 20 Hz); the
  differential pressure, AIRSPEED and VFR_HUD all derive from the faulty value;
* gnss kinds act on the GNSS velocity: ``gnss-loss`` removes GLOBAL_POSITION_INT and
  makes GPS_RAW_INT report no fix, ``gnss-frozen`` / ``gnss-zero`` change the
  velocity of both;
* ``rpm-zero`` acts on the propeller (pusher / tractor) ESC RPM, as the paper's
  pusher RPM sensor fault;
* ``skew-stuck`` holds the SKEW value sent (the real skew keeps moving).
"""

from __future__ import annotations

import math
import re
import zlib
from dataclasses import dataclass, field

import numpy as np

Vec3 = tuple[float, float, float]

try:  # the shared implementation, once its package exports it
    from synthair_companion.faults import FaultInjector as _SharedInjector  # type: ignore
    from synthair_companion.faults import parse_fault as _shared_parse  # type: ignore

    SHARED = True
except ImportError:  # pragma: no cover - depends on the other module's progress
    _SharedInjector = None
    _shared_parse = None
    SHARED = False

#: kind -> (target, param: "none" | "required" | "optional", default param,
#: default duration [s], help)
KINDS: dict[str, tuple[str, str, float | None, float | None, str]] = {
    "pitot-drop": ("pitot", "none", None, None, "reads 0 m/s"),
    "pitot-const": ("pitot", "required", None, None, "reads a constant PARAM m/s"),
    "pitot-ramp": ("pitot", "required", None, None, "error grows at PARAM m/s per s"),
    "pitot-drift": ("pitot", "required", None, None,
                    "scale drift, PARAM m/s per s at the onset airspeed"),
    "pitot-frozen": ("pitot", "none", None, None, "holds the last reading"),
    "pitot-noise": ("pitot", "optional", 2.0, 5.0, "noise burst, sigma PARAM m/s (5 s)"),
    "pitot-intermittent": ("pitot", "optional", 1.0, None,
                           "0 m/s for the first half of every PARAM s"),
    "gnss-loss": ("gnss", "optional", None, None, "no GNSS velocity for PARAM s"),
    "gnss-frozen": ("gnss", "none", None, None, "GNSS velocity held"),
    "gnss-zero": ("gnss", "none", None, None, "GNSS velocity reads 0"),
    "rpm-zero": ("rpm", "none", None, None, "propeller RPM reads 0"),
    "skew-stuck": ("skew", "none", None, None, "skew sensor held"),
}

_RE = re.compile(
    r"^(?P<kind>[A-Za-z][A-Za-z0-9_-]*)@(?P<t>[^:/]*)(?::(?P<param>[^/]*))?(?:/(?P<dur>.*))?$"
)


@dataclass(frozen=True, slots=True)
class LocalFaultSpec:
    kind: str
    t_start_s: float
    param: float | None = None
    duration_s: float | None = None

    @property
    def target(self) -> str:
        return KINDS[self.kind][0]

    @property
    def t_end_s(self) -> float:
        return self.t_start_s + self.duration_s if self.duration_s is not None else math.inf

    def active(self, t: float) -> bool:
        return self.t_start_s <= t < self.t_end_s

    def __str__(self) -> str:
        s = f"{self.kind}@{self.t_start_s:g}"
        if self.param is not None:
            s += f":{self.param:g}"
        if self.duration_s is not None:
            s += f"/{self.duration_s:g}"
        return s


def _num(text: str, what: str, spec: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ValueError(f"fault {spec!r}: {what} {text!r} is not a number") from None
    if not math.isfinite(x):
        raise ValueError(f"fault {spec!r}: {what} must be finite")
    return x


def _local_parse(text: str) -> LocalFaultSpec:
    m = _RE.match(text.strip())
    if m is None:
        raise ValueError(f"fault {text!r}: expected KIND@T[:PARAM][/DURATION], e.g. pitot-drop@60")
    kind = m["kind"].lower()
    if kind not in KINDS:
        raise ValueError(f"fault {text!r}: unknown kind {kind!r} (known: {', '.join(KINDS)})")
    _target, pkind, pdef, ddef, _help = KINDS[kind]
    t = _num(m["t"], "onset time", text)
    if t < 0:
        raise ValueError(f"fault {text!r}: onset time must be >= 0 s")
    param = None if m["param"] is None else _num(m["param"], "parameter", text)
    dur = None if m["dur"] is None else _num(m["dur"], "duration", text)
    if pkind == "none" and param is not None:
        raise ValueError(f"fault {text!r}: {kind} takes no parameter")
    if pkind == "required" and param is None:
        raise ValueError(f"fault {text!r}: {kind} needs :PARAM")
    if dur is not None and dur <= 0:
        raise ValueError(f"fault {text!r}: duration must be > 0 s")
    if kind == "gnss-loss" and param is not None:
        if param <= 0:
            raise ValueError(f"fault {text!r}: gnss-loss duration must be > 0 s")
        dur, param = param, None
    if kind in ("pitot-noise", "pitot-intermittent") and param is not None and param <= 0:
        raise ValueError(f"fault {text!r}: parameter must be > 0")
    if kind in ("pitot-ramp", "pitot-drift") and param == 0:
        raise ValueError(f"fault {text!r}: rate must be nonzero")
    if kind == "pitot-const" and param is not None and param < 0:
        raise ValueError(f"fault {text!r}: airspeed must be >= 0 m/s")
    if param is None and pdef is not None:
        param = pdef
    if dur is None and ddef is not None:
        dur = ddef
    return LocalFaultSpec(kind, t, param, dur)


@dataclass
class _State:
    rng: np.random.Generator
    last: float | Vec3 | None = None
    held: float | Vec3 | None = None
    onset: float | None = None
    active: bool = False


@dataclass
class _LocalInjector:
    faults: list
    seed: int = 0
    _states: dict = field(default_factory=dict)

    def _st(self, i: int, stream: str) -> _State:
        k = (i, stream)
        if k not in self._states:
            ss = np.random.SeedSequence(int(self.seed), spawn_key=(i, zlib.crc32(stream.encode())))
            self._states[k] = _State(np.random.default_rng(ss))
        return self._states[k]

    def _track(self, f, t, value, st) -> bool:
        act = f.active(t)
        if not act:
            st.active, st.held, st.onset = False, None, None
            st.last = value
        elif not st.active:
            st.active = True
            st.held = st.last if st.last is not None else value
            st.onset = value if isinstance(value, float) else None
        return act

    def airspeed(self, t: float, v: float, stream: str = "pitot") -> float:
        for i, f in enumerate(self.faults):
            if f.target != "pitot":
                continue
            st = self._st(i, stream)
            if not self._track(f, t, v, st):
                continue
            dt, p, k = t - f.t_start_s, f.param, f.kind
            if k == "pitot-drop":
                v = 0.0
            elif k == "pitot-const":
                v = float(p)
            elif k == "pitot-ramp":
                v = max(0.0, v + p * dt)
            elif k == "pitot-drift":
                ref = max(st.onset if st.onset is not None else v, 1.0)
                v = v * max(0.0, 1.0 + p * dt / ref)
            elif k == "pitot-frozen":
                v = st.held
            elif k == "pitot-noise":
                v = max(0.0, v + p * float(st.rng.standard_normal()))
            elif k == "pitot-intermittent":
                v = 0.0 if math.fmod(max(dt, 0.0), p) < 0.5 * p else v
        return v

    def velocity(self, t: float, vel: Vec3, stream: str = "gnss") -> Vec3 | None:
        out: Vec3 | None = vel
        for i, f in enumerate(self.faults):
            if f.target != "gnss":
                continue
            st = self._st(i, stream)
            if not self._track(f, t, vel if out is None else out, st) or out is None:
                continue
            if f.kind == "gnss-loss":
                out = None
            elif f.kind == "gnss-frozen":
                out = st.held
            elif f.kind == "gnss-zero":
                out = (0.0, 0.0, 0.0)
        return out

    def scalar(self, t: float, value: float, channel: str, stream: str | None = None) -> float:
        for i, f in enumerate(self.faults):
            if f.target != channel:
                continue
            st = self._st(i, stream or channel)
            if not self._track(f, t, value, st):
                continue
            value = 0.0 if f.kind == "rpm-zero" else st.held
        return value

    def rpm(self, t: float, value: float, stream: str = "rpm") -> float:
        return self.scalar(t, value, "rpm", stream)

    def skew(self, t: float, value: float, stream: str = "skew") -> float:
        return self.scalar(t, value, "skew", stream)


def parse_fault(text: str):
    """``KIND@T[:PARAM][/DURATION]`` -> a fault spec (shared FaultSpec when available).
    Raises ValueError with a one-line reason."""
    if _shared_parse is not None:
        return _shared_parse(text)
    return _local_parse(text)


def make_injector(faults: list, seed: int):
    """An injector with ``airspeed``, ``velocity``, ``rpm`` and ``skew`` methods."""
    if _SharedInjector is not None:
        return _SharedInjector(faults, seed=seed)
    return _LocalInjector(list(faults), seed)


def fault_kinds_help() -> str:
    """One line per kind, for ``synthair sim --help`` (the shared module's text when
    it is available)."""
    if SHARED:
        from synthair_companion.faults import KINDS as shared_kinds  # type: ignore

        return "\n".join(f"  {k:<19} {v.param_doc}" for k, v in shared_kinds.items())
    return "\n".join(f"  {k:<19} {v[4]}" for k, v in KINDS.items())


def local_injector(faults: list[str], seed: int) -> _LocalInjector:
    """The built-in fallback (tests compare it with the shared module)."""
    return _LocalInjector([_local_parse(f) for f in faults], seed)


def targets_active(faults: list, t: float) -> dict[str, bool]:
    """Which sensors have an active fault at ``t`` (truth columns)."""
    out = {"pitot": False, "gnss": False, "rpm": False, "skew": False}
    for f in faults:
        if f.active(t):
            out[f.target] = True
    return out
