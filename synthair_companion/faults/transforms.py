"""Pure per-sample fault laws, the small explicit state they need, and an injector
that applies a list of faults to named sensor streams.

Every law maps ``(t_rel_s, healthy value, state) -> faulty value``. ``t_rel_s`` is
seconds from the origin the fault times refer to (first record of a log, start of a
simulated flight); ``t0`` is the fault onset and ``t1`` its end (``inf`` without a
duration). Outside ``[t0, t1)`` the value passes through unchanged.

Laws (speeds in m/s, rates in m/s per s, healthy reading ``v(t)``). The pitot laws act
on whatever airspeed the caller hands in: the tlog rewriter passes the equivalent
airspeed each message carries (what the sensor measures); a simulator may pass its
sensor's EAS or TAS (a constant or a rate then refers to that quantity):

* ``pitot-drop``: 0
* ``pitot-const:C``: C
* ``pitot-ramp:R``: max(0, v(t) + R (t - t0)) -- an additive error growing at R
* ``pitot-drift:R``: v(t) * max(0, 1 + R (t - t0) / V0), V0 = max(v at the first
  sample at or after t0, 1 m/s): a scale factor, so the error follows the airspeed
  and grows at exactly R while the airspeed stays at V0
* ``pitot-frozen``: the last healthy value seen before t0 (the first value at or
  after t0 when there was none)
* ``pitot-noise:S``: max(0, v(t) + S n), n ~ N(0, 1) from the state's seeded generator
* ``pitot-intermittent:P``: 0 during the first half of every period P counted from
  t0, v(t) during the second half
* ``gnss-loss``: no sample (``None``)
* ``gnss-frozen``: the last healthy velocity before t0 (or the first during the fault)
* ``gnss-zero``: (0, 0, 0) (a NaN component, e.g. GPS_RAW_INT's unknown vertical,
  stays NaN)
* ``rpm-zero``: 0
* ``rpm-frozen``: the last healthy RPM before t0 (or the first during the fault)
* ``rpm-scaled:K``: K v(t)
* ``hover-rpm-zero``, ``hover-rpm-frozen``, ``hover-rpm-scaled:K``: the same laws on
  the hover rotors' RPM
* ``skew-stuck``: the last healthy skew before t0 (or the first during the fault)
* ``accel-{x,y,z}-bias:B``: a(t) + B on that body axis of the specific force [m/s^2];
  the other two axes pass through
* ``accel-{x,y,z}-stuck``: that axis holds its last healthy value before t0 (or the
  first during the fault)

State: one :class:`FaultState` per (fault, stream). Call the law for *every* sample of
the stream in time order, also while the fault is inactive, so the state knows the
last healthy value (frozen/stuck) and the onset value (drift). Noise draws come from
the state's own ``numpy.random.Generator``, seeded from ``(seed, fault index,
stream name)``, so a run is reproducible and adding a stream does not change the
numbers of another.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from synthair_companion.faults.spec import FaultSpec

Vec3 = tuple[float, float, float]

#: Drift reference speed floor [m/s] (a drift starting at rest still has a scale).
DRIFT_MIN_REFERENCE_MPS = 1.0


def make_rng(seed: int, index: int = 0, stream: str = "") -> np.random.Generator:
    """The generator of one (fault index, stream) pair: independent, reproducible."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(int(index), zlib.crc32(stream.encode())))
    return np.random.default_rng(ss)


@dataclass
class FaultState:
    """Mutable state of one fault on one stream (see the module docstring)."""

    rng: np.random.Generator = field(default_factory=lambda: make_rng(0))
    #: Last healthy scalar / vector seen while the fault was inactive.
    last_healthy: float | None = None
    last_healthy_vec: Vec3 | None = None
    #: Value held while active (frozen/stuck kinds); set at the first active sample.
    held: float | None = None
    held_vec: Vec3 | None = None
    #: Healthy reading at the first active sample (drift reference V0).
    onset_value: float | None = None
    active: bool = False
    #: Number of samples the fault changed (or dropped).
    changed: int = 0


def _enter(state: FaultState, value: float | None = None, vec: Vec3 | None = None) -> None:
    """First active sample: latch the held values and the onset value."""
    state.active = True
    if value is not None:
        state.held = state.last_healthy if state.last_healthy is not None else value
        state.onset_value = value
    if vec is not None:
        state.held_vec = state.last_healthy_vec if state.last_healthy_vec is not None else vec


def _leave(state: FaultState) -> None:
    state.active = False
    state.held = None
    state.held_vec = None
    state.onset_value = None


def airspeed_law(
    kind: str, param: float | None, t0: float, t: float, v: float, state: FaultState
) -> float:
    """The faulty airspeed [m/s] of an active pitot fault (no activity check here)."""
    dt = t - t0
    if kind == "pitot-drop":
        return 0.0
    if kind == "pitot-const":
        assert param is not None
        return float(param)
    if kind == "pitot-ramp":
        assert param is not None
        return max(0.0, v + param * dt)
    if kind == "pitot-drift":
        assert param is not None
        ref = max(state.onset_value if state.onset_value is not None else v,
                  DRIFT_MIN_REFERENCE_MPS)
        return v * max(0.0, 1.0 + param * dt / ref)
    if kind == "pitot-frozen":
        return state.held if state.held is not None else v
    if kind == "pitot-noise":
        assert param is not None
        return max(0.0, v + param * float(state.rng.standard_normal()))
    if kind == "pitot-intermittent":
        assert param is not None
        return 0.0 if math.fmod(max(dt, 0.0), param) < 0.5 * param else v
    raise ValueError(f"{kind} is not a pitot fault")


def velocity_law(kind: str, vel: Vec3, state: FaultState) -> Vec3 | None:
    """The faulty NED velocity [m/s] of an active GNSS fault; None = sample dropped."""
    if kind == "gnss-loss":
        return None
    if kind == "gnss-frozen":
        return state.held_vec if state.held_vec is not None else vel
    if kind == "gnss-zero":
        return tuple(0.0 if math.isfinite(c) else c for c in vel)  # type: ignore[return-value]
    raise ValueError(f"{kind} is not a GNSS fault")


def scalar_law(kind: str, value: float, state: FaultState,
               param: float | None = None) -> float:
    """The faulty RPM / skew of an active (hover-)rpm-zero / -frozen / -scaled or
    skew-stuck fault (``param``: the scaled kinds' factor)."""
    if kind in ("rpm-zero", "hover-rpm-zero"):
        return 0.0
    if kind in ("rpm-scaled", "hover-rpm-scaled"):
        assert param is not None
        return param * value
    if kind in ("skew-stuck", "rpm-frozen", "hover-rpm-frozen"):
        return state.held if state.held is not None else value
    raise ValueError(f"{kind} is not an RPM or skew fault")


def accel_law(kind: str, value: float, state: FaultState,
              param: float | None = None) -> float:
    """The faulty value [m/s^2] of the faulted axis of an active accel-*-bias /
    accel-*-stuck fault (``param``: the bias)."""
    if kind.startswith("accel-") and kind.endswith("-bias"):
        assert param is not None
        return value + param
    if kind.startswith("accel-") and kind.endswith("-stuck"):
        return state.held if state.held is not None else value
    raise ValueError(f"{kind} is not an accelerometer fault")


def track_scalar(active: bool, value: float, state: FaultState) -> None:
    """Keep the state's healthy history / onset in step with one scalar sample."""
    if not active:
        if state.active:
            _leave(state)
        state.last_healthy = value
    elif not state.active:
        _enter(state, value=value)


def track_vector(active: bool, vel: Vec3, state: FaultState) -> None:
    if not active:
        if state.active:
            _leave(state)
        state.last_healthy_vec = vel
    elif not state.active:
        _enter(state, vec=vel)


class FaultInjector:
    """Applies several faults, in the given order, to named streams.

    A stream is one sensor channel with its own history, e.g. ``"pitot"`` in a
    simulator, or ``"SCALED_PRESSURE"`` and ``"VFR_HUD"`` in a log (each message holds
    its own frozen value). Faults for another sensor pass a value through unchanged.

    >>> from synthair_companion.faults import parse_fault
    >>> inj = FaultInjector([parse_fault("pitot-drop@10/5")], seed=1)
    >>> inj.airspeed(9.9, 20.0), inj.airspeed(10.0, 20.0), inj.airspeed(15.0, 20.0)
    (20.0, 0.0, 20.0)
    """

    def __init__(self, faults: Sequence[FaultSpec], seed: int = 0):
        self.faults = list(faults)
        self.seed = int(seed)
        self._states: dict[tuple[int, str], FaultState] = {}
        #: the sensors some fault acts on (a stream of another passes through at once)
        self.targets = frozenset(f.target for f in self.faults)

    def state(self, index: int, stream: str) -> FaultState:
        key = (index, stream)
        st = self._states.get(key)
        if st is None:
            st = self.faults[index].new_state(self.seed, index, stream)
            self._states[key] = st
        return st

    def active(self, t_rel_s: float) -> list[FaultSpec]:
        return [f for f in self.faults if f.active(t_rel_s)]

    def airspeed(self, t_rel_s: float, healthy_mps: float, stream: str = "pitot") -> float:
        v = healthy_mps
        for i, f in enumerate(self.faults):
            if f.target == "pitot":
                v = f.apply_airspeed(t_rel_s, v, self.state(i, stream))
        return v

    def velocity(self, t_rel_s: float, vel_ned: Vec3, stream: str = "gnss") -> Vec3 | None:
        v: Vec3 | None = vel_ned
        for i, f in enumerate(self.faults):
            if f.target == "gnss":
                if v is None:
                    # Dropped by an earlier fault: keep the later faults' clocks honest.
                    f.apply_velocity(t_rel_s, vel_ned, self.state(i, stream))
                    continue
                v = f.apply_velocity(t_rel_s, v, self.state(i, stream))
        return v

    def scalar(self, t_rel_s: float, value: float, channel: str, stream: str | None = None
               ) -> float:
        """``channel`` is ``"rpm"`` (pusher), ``"hover_rpm"`` or ``"skew"``."""
        if channel not in self.targets:
            return value
        v = value
        for i, f in enumerate(self.faults):
            if f.target == channel:
                v = f.apply_scalar(t_rel_s, v, self.state(i, stream or channel), channel)
        return v

    def rpm(self, t_rel_s: float, value: float, stream: str = "rpm") -> float:
        return self.scalar(t_rel_s, value, "rpm", stream)

    def hover_rpm(self, t_rel_s: float, value: float, stream: str = "hover_rpm") -> float:
        return self.scalar(t_rel_s, value, "hover_rpm", stream)

    def skew(self, t_rel_s: float, value: float, stream: str = "skew") -> float:
        return self.scalar(t_rel_s, value, "skew", stream)

    def accel(self, t_rel_s: float, acc: Vec3, stream: str = "accel") -> Vec3:
        """The body specific force (FRD, m/s^2) after the accel faults."""
        if "accel" not in self.targets:
            return acc
        a = acc
        for i, f in enumerate(self.faults):
            if f.target == "accel":
                a = f.apply_accel(t_rel_s, a, self.state(i, stream))
        return a

    @property
    def states(self) -> dict[tuple[int, str], FaultState]:
        return dict(self._states)
