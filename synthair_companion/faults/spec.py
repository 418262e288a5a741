"""Fault specifications: ``KIND@T[:PARAM][/DURATION]``.

``T`` is the onset in seconds from the first record of a log (``synthair inject``)
or from the start of a simulated flight (``synthair sim``); ``DURATION`` [s], when
given, ends the fault (the sensor is healthy again from ``T + DURATION``, to test
recovery); without it the fault lasts to the end. Examples::

    pitot-drop@60             blocked pitot: reads 0 from 60 s on
    pitot-const@60:8.5        reads a constant 8.5 m/s
    pitot-ramp@60:-2.5        error grows at -2.5 m/s per s (floored at 0 m/s)
    pitot-drift@60:-0.1/40    scale drift, -0.1 m/s per s at the onset airspeed, 40 s
    pitot-frozen@60/10        holds the last reading for 10 s
    pitot-noise@60:3          noise burst, sigma 3 m/s, 5 s (default duration)
    pitot-intermittent@60:2/20  0 for 1 s of every 2 s, for 20 s
    gnss-loss@60:5            no velocity messages for 5 s (same as gnss-loss@60/5)
    gnss-frozen@60/5  gnss-zero@60/5  rpm-zero@60  skew-stuck@60
    rpm-frozen@60     rpm-scaled@60:0.5   RPM held / read at half the truth
    hover-rpm-zero@60  hover-rpm-frozen@60  hover-rpm-scaled@60:0.5   the same, hover rotors
    accel-x-bias@60:2/10      body x specific force reads 2 m/s^2 more, for 10 s
    accel-z-stuck@60          body z specific force holds its last value

The ``rpm-*`` kinds act on the pusher (propeller) RPM, the ``hover-rpm-*`` kinds on the
hover rotors' RPM; the ``accel-*`` kinds act on one body axis (x, y or z, FRD) of the
specific force the autopilot reports.

The laws and the per-stream state are in :mod:`synthair_companion.faults.transforms`.
A :class:`FaultSpec` is immutable; what changes over time lives in a
:class:`~synthair_companion.faults.transforms.FaultState` that the caller owns
(``spec.new_state(seed, index, stream)``), so one spec can drive any number of
streams, simulated or recorded.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

from synthair_companion.faults.transforms import (
    FaultState,
    Vec3,
    accel_law,
    airspeed_law,
    make_rng,
    scalar_law,
    track_scalar,
    track_vector,
    velocity_law,
)

Target = Literal["pitot", "gnss", "rpm", "hover_rpm", "skew", "accel"]

#: Largest |bias| [m/s^2] of an accel-*-bias kind: the decoder rejects a specific force
#: beyond 16 g as corruption, so a larger bias would only remove the samples.
MAX_ACCEL_BIAS_MPS2 = 16 * 9.80665


@dataclass(frozen=True, slots=True)
class KindInfo:
    target: Target
    #: "none": no PARAM allowed; "required"; "optional" (``default_param`` applies).
    param: Literal["none", "required", "optional"]
    param_doc: str = ""
    default_param: float | None = None
    #: Duration [s] when none is given (None: to the end).
    default_duration_s: float | None = None
    #: Body axis (0 x, 1 y, 2 z) of an accel kind; None for the other targets.
    axis: int | None = None


#: Every fault kind, what it acts on and what PARAM means.
KINDS: dict[str, KindInfo] = {
    "pitot-drop": KindInfo("pitot", "none", "abrupt drop to 0 m/s"),
    "pitot-const": KindInfo("pitot", "required", "constant airspeed [m/s], >= 0"),
    "pitot-ramp": KindInfo("pitot", "required", "error rate [m/s per s], nonzero"),
    "pitot-drift": KindInfo("pitot", "required", "scale drift rate [m/s per s at the onset "
                            "airspeed], nonzero"),
    "pitot-frozen": KindInfo("pitot", "none", "holds the last value"),
    "pitot-noise": KindInfo("pitot", "optional", "noise sigma [m/s], > 0", 2.0, 5.0),
    "pitot-intermittent": KindInfo("pitot", "optional", "dropout period [s] (0 m/s for the "
                                   "first half of each period), > 0", 1.0),
    #: gnss-loss's PARAM is its duration: parse_fault moves it to ``duration_s``.
    "gnss-loss": KindInfo("gnss", "optional", "duration [s] (same as /DURATION)"),
    "gnss-frozen": KindInfo("gnss", "none", "velocity held"),
    "gnss-zero": KindInfo("gnss", "none", "velocity reads 0"),
    "rpm-zero": KindInfo("rpm", "none", "pusher RPM reads 0"),
    "rpm-frozen": KindInfo("rpm", "none", "pusher RPM holds the last value"),
    "rpm-scaled": KindInfo("rpm", "required", "pusher RPM reads this factor times the truth, "
                           ">= 0 and not 1"),
    "hover-rpm-zero": KindInfo("hover_rpm", "none", "hover-rotor RPM reads 0"),
    "hover-rpm-frozen": KindInfo("hover_rpm", "none", "hover-rotor RPM holds the last value"),
    "hover-rpm-scaled": KindInfo("hover_rpm", "required", "hover-rotor RPM reads this factor "
                                 "times the truth, >= 0 and not 1"),
    "skew-stuck": KindInfo("skew", "none", "skew held"),
    **{f"accel-{a}-bias": KindInfo("accel", "required", f"bias added to the body {a} "
                                   "specific force [m/s^2], nonzero, |bias| <= 16 g", axis=i)
       for i, a in enumerate("xyz")},
    **{f"accel-{a}-stuck": KindInfo("accel", "none", f"body {a} specific force holds the "
                                    "last value", axis=i)
       for i, a in enumerate("xyz")},
}

_SCALED_KINDS = ("rpm-scaled", "hover-rpm-scaled")
_BIAS_KINDS = tuple(k for k in KINDS if k.startswith("accel-") and k.endswith("-bias"))

_SPEC_RE = re.compile(
    r"^(?P<kind>[A-Za-z][A-Za-z0-9_-]*)@(?P<t>[^:/]*)(?::(?P<param>[^/]*))?(?:/(?P<dur>.*))?$"
)


def _number(text: str, what: str, spec: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ValueError(f"fault {spec!r}: {what} {text!r} is not a number") from None
    if not math.isfinite(x):
        raise ValueError(f"fault {spec!r}: {what} must be finite")
    return x


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """One fault: ``kind`` from :data:`KINDS`, onset ``t_start_s``, effective ``param``
    (defaults applied; None for kinds without one) and ``duration_s`` (None = to the
    end)."""

    kind: str
    t_start_s: float
    param: float | None = None
    duration_s: float | None = None

    def __post_init__(self) -> None:
        info = KINDS.get(self.kind)
        if info is None:
            raise ValueError(f"unknown fault kind {self.kind!r} (known: {', '.join(KINDS)})")
        if not (math.isfinite(self.t_start_s) and self.t_start_s >= 0):
            raise ValueError(f"fault {self.kind}: onset must be >= 0 s, got {self.t_start_s}")
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0
        ):
            raise ValueError(f"fault {self.kind}: duration must be > 0 s, got {self.duration_s}")
        p = self.param
        if self.kind == "gnss-loss" and p is not None:
            raise ValueError("fault gnss-loss: give its duration as duration_s, not param")
        if info.param == "none" and p is not None:
            raise ValueError(f"fault {self.kind} takes no parameter (got {p})")
        if info.param == "required" and p is None:
            raise ValueError(f"fault {self.kind} needs a parameter: {info.param_doc}")
        if p is not None:
            if self.kind == "pitot-const" and p < 0:
                raise ValueError(f"fault {self.kind}: airspeed must be >= 0 m/s, got {p}")
            if self.kind in ("pitot-ramp", "pitot-drift") and p == 0:
                raise ValueError(f"fault {self.kind}: rate must be nonzero")
            if self.kind in _SCALED_KINDS and (p < 0 or p == 1):
                raise ValueError(f"fault {self.kind}: factor must be >= 0 and not 1, got {p}")
            if self.kind in _BIAS_KINDS and p == 0:
                raise ValueError(f"fault {self.kind}: bias must be nonzero")
            if self.kind in _BIAS_KINDS and abs(p) > MAX_ACCEL_BIAS_MPS2:
                raise ValueError(f"fault {self.kind}: |bias| must be <= 16 g "
                                 f"({MAX_ACCEL_BIAS_MPS2:.1f} m/s^2), got {p}")
            if self.kind in ("pitot-noise", "pitot-intermittent") and p <= 0:
                raise ValueError(f"fault {self.kind}: parameter must be > 0, got {p}")

    # ------------------------------------------------------------------ describing
    @property
    def target(self) -> Target:
        """Which sensor the fault acts on: "pitot", "gnss", "rpm" (pusher),
        "hover_rpm", "skew" or "accel"."""
        return KINDS[self.kind].target

    @property
    def axis(self) -> int | None:
        """Body axis (0 x, 1 y, 2 z) of an accel fault; None for the other targets."""
        return KINDS[self.kind].axis

    @property
    def t_end_s(self) -> float:
        """End of the fault [s]; ``inf`` when it lasts to the end."""
        return self.t_start_s + self.duration_s if self.duration_s is not None else math.inf

    def active(self, t_rel_s: float) -> bool:
        """True while ``t_start_s <= t_rel_s < t_end_s``."""
        return self.t_start_s <= t_rel_s < self.t_end_s

    def __str__(self) -> str:
        s = f"{self.kind}@{self.t_start_s:g}"
        if self.param is not None:
            s += f":{self.param:g}"
        if self.duration_s is not None:
            s += f"/{self.duration_s:g}"
        return s

    def describe(self) -> str:
        end = "end of log" if self.duration_s is None else f"{self.t_end_s:g} s"
        p = "" if self.param is None else f"; PARAM {self.param:g} = {KINDS[self.kind].param_doc}"
        return f"{self.kind} on {self.target} from {self.t_start_s:g} s to {end}{p}"

    # ------------------------------------------------------------------ state
    def new_state(self, seed: int = 0, index: int = 0, stream: str = "") -> FaultState:
        """A fresh state for one stream; noise is seeded from (seed, index, stream)."""
        return FaultState(rng=make_rng(seed, index, stream))

    # ------------------------------------------------------------------ transforms
    def apply_airspeed(self, t_rel_s: float, healthy_mps: float, state: FaultState) -> float:
        """The pitot airspeed [m/s] this fault makes of ``healthy_mps`` at ``t_rel_s``.
        Non-pitot faults return it unchanged. Call for every sample (module doc)."""
        if self.target != "pitot":
            return healthy_mps
        act = self.active(t_rel_s)
        track_scalar(act, healthy_mps, state)
        if not act:
            return healthy_mps
        state.changed += 1
        return airspeed_law(self.kind, self.param, self.t_start_s, t_rel_s, healthy_mps, state)

    def apply_velocity(self, t_rel_s: float, vel_ned: Vec3, state: FaultState) -> Vec3 | None:
        """The GNSS velocity (NED, m/s) after the fault; None when the sample is dropped
        (gnss-loss). Non-GNSS faults return it unchanged."""
        if self.target != "gnss":
            return vel_ned
        act = self.active(t_rel_s)
        track_vector(act, vel_ned, state)
        if not act:
            return vel_ned
        state.changed += 1
        return velocity_law(self.kind, vel_ned, state)

    def apply_scalar(self, t_rel_s: float, value: float, state: FaultState,
                     channel: Literal["rpm", "hover_rpm", "skew"]) -> float:
        """Pusher RPM, hover-rotor RPM or skew (any unit) after the fault; ``channel``
        says which sensor ``value`` comes from, a fault for another sensor returns it
        unchanged."""
        if self.target != channel:
            return value
        act = self.active(t_rel_s)
        track_scalar(act, value, state)
        if not act:
            return value
        state.changed += 1
        return scalar_law(self.kind, value, state, self.param)

    def apply_accel(self, t_rel_s: float, acc: Vec3, state: FaultState) -> Vec3:
        """The body specific force (FRD, m/s^2) after the fault: only the fault's axis
        changes. Non-accel faults return it unchanged."""
        axis = self.axis
        if axis is None:
            return acc
        value = acc[axis]
        act = self.active(t_rel_s)
        track_scalar(act, value, state)
        if not act:
            return acc
        state.changed += 1
        out = list(acc)
        out[axis] = accel_law(self.kind, value, state, self.param)
        return (out[0], out[1], out[2])


def parse_fault(text: str) -> FaultSpec:
    """Parse ``KIND@T[:PARAM][/DURATION]`` (see the module docstring). Raises
    ValueError with a message naming the bad part."""
    if not isinstance(text, str):
        raise ValueError(f"fault spec must be a string, got {type(text).__name__}")
    spec = text.strip()
    m = _SPEC_RE.match(spec)
    if m is None:
        raise ValueError(
            f"fault {text!r}: expected KIND@T[:PARAM][/DURATION], e.g. pitot-drop@60 "
            "or pitot-ramp@60:-2.5/20"
        )
    kind = m["kind"].lower()
    if kind not in KINDS:
        raise ValueError(f"fault {text!r}: unknown kind {kind!r} (known: {', '.join(KINDS)})")
    info = KINDS[kind]
    if not m["t"].strip():
        raise ValueError(f"fault {text!r}: missing onset time after '@'")
    t = _number(m["t"].strip(), "onset time", text)
    if t < 0:
        raise ValueError(f"fault {text!r}: onset time must be >= 0 s")
    param = None
    if m["param"] is not None:
        if not m["param"].strip():
            raise ValueError(f"fault {text!r}: empty parameter after ':'")
        if info.param == "none":
            raise ValueError(f"fault {text!r}: {kind} takes no parameter")
        param = _number(m["param"].strip(), "parameter", text)
    dur = None
    if m["dur"] is not None:
        if not m["dur"].strip():
            raise ValueError(f"fault {text!r}: empty duration after '/'")
        dur = _number(m["dur"].strip(), "duration", text)
        if dur <= 0:
            raise ValueError(f"fault {text!r}: duration must be > 0 s")
    if info.param == "required" and param is None:
        raise ValueError(f"fault {text!r}: {kind} needs :PARAM ({info.param_doc})")
    if kind == "gnss-loss" and param is not None:
        if param <= 0:
            raise ValueError(f"fault {text!r}: gnss-loss duration must be > 0 s")
        if dur is not None and abs(dur - param) > 1e-9:
            raise ValueError(f"fault {text!r}: gnss-loss duration given twice ({param:g} and "
                             f"{dur:g} s)")
        dur, param = param, None
    if param is None and info.default_param is not None:
        param = info.default_param
    if dur is None and info.default_duration_s is not None:
        dur = info.default_duration_s
    try:
        return FaultSpec(kind, t, param, dur)
    except ValueError as exc:
        reason = re.sub(r"^fault [a-z-]+: ", "", str(exc))
        raise ValueError(f"fault {text!r}: {reason}") from None


def parse_faults(texts: Iterable[str]) -> list[FaultSpec]:
    return [parse_fault(t) for t in texts]
