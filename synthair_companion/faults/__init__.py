"""Sensor fault injection, shared by ``synthair inject`` (recorded tlogs) and the
simulator (``synthair sim --fault``).

* :func:`parse_fault` turns ``KIND@T[:PARAM][/DURATION]`` into a :class:`FaultSpec`
  (kinds and their parameters in :data:`KINDS`).
* A :class:`FaultSpec` exposes pure per-sample transforms --
  ``active(t)``, ``apply_airspeed(t, v, state)``, ``apply_velocity(t, vel_ned, state)``
  (None = sample dropped), ``apply_scalar(t, value, state, channel)`` (pusher RPM,
  hover-rotor RPM, skew) and ``apply_accel(t, acc, state)`` -- with the mutable part
  in a :class:`FaultState` (``spec.new_state(seed, index, stream)``).
  :class:`FaultInjector` applies a list of faults to named streams and keeps the
  states. The laws are documented in :mod:`synthair_companion.faults.transforms`.
* :func:`rewrite_tlog` applies faults to a recorded tlog (valid CRCs, byte-identical
  outside the fault windows); see :mod:`synthair_companion.faults.tlog_rewrite`.

Example (a simulator loop)::

    from synthair_companion.faults import FaultInjector, parse_fault
    inj = FaultInjector([parse_fault("pitot-ramp@60:-2.5/20")], seed=0)
    for t, tas, vel, acc in samples:
        pitot = inj.airspeed(t, tas)          # every sample, in time order
        gnss = inj.velocity(t, vel)           # None: no GNSS velocity this sample
        acc = inj.accel(t, acc)               # body specific force, m/s^2
"""

from synthair_companion.faults.spec import KINDS, FaultSpec, KindInfo, parse_fault, parse_faults
from synthair_companion.faults.transforms import FaultInjector, FaultState, make_rng

__all__ = [
    "KINDS",
    "FaultInjector",
    "FaultSpec",
    "FaultState",
    "KindInfo",
    "RewriteStats",
    "make_rng",
    "parse_fault",
    "parse_faults",
    "rewrite_tlog",
]


def __getattr__(name: str):
    # The tlog rewriter pulls in pymavlink; a simulator that only needs the laws
    # does not pay for it.
    if name in ("rewrite_tlog", "RewriteStats"):
        from synthair_companion.faults import tlog_rewrite

        return getattr(tlog_rewrite, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
