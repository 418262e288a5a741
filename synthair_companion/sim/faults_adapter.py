"""Fault injection for the simulator, through the shared fault module.

``synthair_companion.faults`` (``parse_fault`` and ``FaultInjector``) defines the
fault kinds and their laws for simulated and recorded streams alike. How the simulator
applies them (``t`` = seconds from the start of the flight):

* pitot kinds act on the pitot airspeed stream (EAS, m/s, sampled at 20 Hz); the
  differential pressure, AIRSPEED and VFR_HUD all derive from the faulty value;
* gnss kinds act on the GNSS velocity: ``gnss-loss`` removes GLOBAL_POSITION_INT and
  makes GPS_RAW_INT report no fix, ``gnss-frozen`` / ``gnss-zero`` change the
  velocity of both;
* ``rpm-zero``, ``rpm-frozen``, ``rpm-scaled`` act on the propeller (pusher /
  tractor) ESC RPM, as the paper's pusher RPM sensor fault;
* ``hover-rpm-zero``, ``hover-rpm-frozen``, ``hover-rpm-scaled`` act on each hover
  rotor's ESC RPM and on the RPM the VTOL motor outputs (SERVO_OUTPUT_RAW 5-8) stand
  for, which the shipped quadplane profile reads as its hover RPM; the rotors
  themselves keep turning;
* ``skew-stuck`` holds the SKEW value sent (the real skew keeps moving);
* ``accel-{x,y,z}-bias`` / ``-stuck`` act on that body axis of the specific force
  HIGHRES_IMU reports [m/s^2]; the autopilot's navigation filter (GLOBAL_POSITION_INT)
  keeps the healthy IMU, as a rewritten log does.

Truth CSV: ``rpm_fault`` is 1 while a pusher or a hover RPM fault is active; an accel
fault has no column.
"""

from __future__ import annotations

from synthair_companion.faults import KINDS, FaultInjector
from synthair_companion.faults import parse_fault as parse_fault


def make_injector(faults: list, seed: int) -> FaultInjector:
    """An injector with ``airspeed``, ``velocity``, ``rpm``, ``hover_rpm``, ``skew`` and
    ``accel`` methods."""
    return FaultInjector(faults, seed=seed)


def fault_kinds_help() -> str:
    """One line per kind, for ``synthair sim --help``."""
    return "\n".join(f"  {k:<19} {v.param_doc}" for k, v in KINDS.items())


def targets_active(faults: list, t: float) -> dict[str, bool]:
    """Which sensors have an active fault at ``t`` (truth columns; "rpm" counts the
    pusher and the hover RPM faults)."""
    out = {"pitot": False, "gnss": False, "rpm": False, "hover_rpm": False, "skew": False,
           "accel": False}
    for f in faults:
        if f.active(t):
            out[f.target] = True
    out["rpm"] = out["rpm"] or out["hover_rpm"]
    return out
