"""Scenarios: a vehicle, an atmosphere and a sequence of guidance legs (``legs``,
``fw_legs``).

Scenario builders take the requested total duration and share it between the
flexible legs (hover time, cruise time); the fixed parts (takeoff, transitions,
landing) take what they take, and the simulation always stops at the duration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from synthair_companion.sim.control import clip
from synthair_companion.sim.fw_legs import FwClimb, Loiter, Mission, RailLaunch
from synthair_companion.sim.legs import (
    BackTransition,
    Ground,
    Hover,
    Land,
    Leg,
    Move,
    SkewedFlight,
    Transition,
    VtolTakeoff,
)


@dataclass
class Scenario:
    """A named flight: vehicle, atmosphere and legs (built for a duration)."""

    name: str
    vehicle: str
    description: str
    default_duration_s: float
    wind_mps: float
    wind_from_deg: float
    turbulence: str
    legs: list[Leg] = field(default_factory=list)
    #: Start on a launch rail 1.5 m above ground (fixed wing) instead of the ground.
    rail_start: bool = False
    heading_deg: float = 0.0
    #: Home latitude, longitude [deg] and altitude AMSL [m].
    home: tuple[float, float, float] = (52.0, 4.37, 150.0)


def _split(duration: float, fixed: float, hover_share: float, hover_min: float,
           hover_max: float, fw_min: float) -> tuple[float, float]:
    budget = max(duration - fixed, 0.0)
    hover = clip(hover_share * budget, hover_min, hover_max)
    return hover, max(budget - hover, fw_min)


def _vsqp_transition(d: float) -> list[Leg]:
    hover_s, fw_s = _split(d, 125.0, 0.25, 10.0, 60.0, 20.0)
    return [
        Ground(6.0, arm_after=2.0),
        VtolTakeoff(25.0),
        Hover(hover_s, [Move(0.3 * hover_s, 12.0, 0.0, 0.0, 0.0),
                        Move(0.55 * hover_s, 12.0, 10.0, 3.0, 40.0),
                        Move(0.8 * hover_s, 0.0, 0.0, 0.0, 0.0)]),
        Transition(40.0),
        Mission([(350.0, -250.0), (350.0, 450.0), (-100.0, 450.0), (-100.0, -250.0)],
                50.0, 18.0, fw_s),
        BackTransition(),
        Hover(15.0, [Move(6.0, 0.0, 0.0, 0.0, 30.0)]),
        Land(),
        Ground(None, arm_after=None, armed=False),
    ]


def _vsqp_hover(d: float) -> list[Leg]:
    hover_s = max(d - 45.0, 10.0)
    k = hover_s / 8.0
    moves = [Move(1 * k, 20.0, 0.0, 0.0, 0.0), Move(2 * k, 20.0, 20.0, 5.0, 60.0),
             Move(3 * k, 0.0, 20.0, 5.0, -60.0), Move(4 * k, 0.0, 0.0, 0.0, 0.0),
             Move(5 * k, -15.0, 10.0, -5.0, 90.0), Move(6 * k, 0.0, 0.0, 0.0, 0.0),
             Move(7 * k, 10.0, -10.0, 0.0, -30.0)]
    return [Ground(6.0), VtolTakeoff(20.0), Hover(hover_s, moves, speed=3.0), Land(),
            Ground(None, arm_after=None, armed=False)]


def _vsqp_skewed(d: float) -> list[Leg]:
    hover_s, sk_s = _split(d, 75.0, 0.1, 8.0, 20.0, 20.0)
    return [
        Ground(6.0), VtolTakeoff(25.0), Hover(hover_s),
        SkewedFlight([(200.0, 0.0), (200.0, 250.0), (-50.0, 250.0), (-50.0, 0.0)], 30.0, 12.0,
                     sk_s),
        BackTransition(), Hover(8.0), Land(), Ground(None, arm_after=None, armed=False),
    ]


def _quadplane(d: float) -> list[Leg]:
    hover_s, fw_s = _split(d, 115.0, 0.2, 10.0, 40.0, 20.0)
    return [
        Ground(6.0), VtolTakeoff(30.0),
        Hover(hover_s, [Move(0.5 * hover_s, 10.0, 10.0, 0.0, 30.0)]),
        Transition(60.0, course_deg=40.0),
        Mission([(700.0, 300.0), (300.0, 1000.0), (-400.0, 600.0), (-150.0, -250.0)],
                80.0, 22.0, fw_s),
        BackTransition(), Hover(15.0), Land(), Ground(None, arm_after=None, armed=False),
    ]


def _fw_loiter(d: float) -> list[Leg]:
    return [
        Ground(4.0, arm_after=1.0, phase="forward", heading_deg=300.0),
        RailLaunch(heading_deg=300.0), FwClimb(80.0, 18.0, 300.0),
        Loiter((300.0 * math.cos(math.radians(300)), 300.0 * math.sin(math.radians(300))),
               120.0, 80.0, 20.0, max(d, 10.0)),
    ]


def _fw_straight(d: float) -> list[Leg]:
    return [
        Ground(4.0, arm_after=1.0, phase="forward", heading_deg=300.0),
        RailLaunch(heading_deg=300.0), FwClimb(100.0, 18.0, 300.0),
        Mission([(-200.0, 346.0), (1179.0, 1503.0)], 100.0, 22.0, max(d, 10.0), accept_m=60.0),
    ]


_BUILDERS = {
    "vsqp-transition": ("vsqp", "VSQP: takeoff, hover, transition by the skew schedule "
                        "0->90 deg, forward flight circuit, back-transition, hover, landing",
                        300.0, 6.0, 270.0, "moderate", _vsqp_transition),
    "vsqp-hover-wind": ("vsqp", "VSQP: hover in 8 m/s wind, position and yaw changes, landing",
                        240.0, 8.0, 200.0, "moderate", _vsqp_hover),
    "vsqp-skewed": ("vsqp", "VSQP: sustained 30-60 deg wing skew at 12 m/s around a polygon "
                    "(paper flight 4), 9 m/s wind", 240.0, 9.0, 250.0, "moderate", _vsqp_skewed),
    "quadplane-mission": ("quadplane", "quadplane: VTOL takeoff, hover, transition, 4-point "
                          "fixed-wing mission at 80 m, back-transition, landing", 300.0, 4.0, 60.0,
                          "light", _quadplane),
    "fixedwing-loiter": ("fixedwing", "fixed wing: catapult launch, climb, loiter r=120 m in "
                         "8 m/s wind", 300.0, 8.0, 120.0, "moderate", _fw_loiter),
    "fixedwing-straight": ("fixedwing", "fixed wing: catapult launch, long straight legs "
                           "(low excitation) in 8 m/s wind", 300.0, 8.0, 120.0, "light",
                           _fw_straight),
}

SCENARIOS: tuple[str, ...] = tuple(_BUILDERS)
#: Scenario vehicle -> the shipped profile its user runs (``synthair run --profile NAME``).
PROFILE_OF = {"vsqp": "vsqp", "quadplane": "quadplane", "fixedwing": "fixedwing"}


def scenario_help() -> str:
    return "\n".join(
        f"  {n:<19} {b[1]} (default {b[2]:g} s, wind {b[3]:g} m/s, {b[5]} turbulence)"
        for n, b in _BUILDERS.items()
    )


def build_scenario(name: str, duration_s: float | None = None, wind_mps: float | None = None,
                   wind_from_deg: float | None = None, turbulence: str | None = None) -> Scenario:
    """The legs of scenario ``name`` for ``duration_s`` (its default if None)."""
    if name not in _BUILDERS:
        raise ValueError(f"unknown scenario {name!r} (choose from {', '.join(SCENARIOS)})")
    veh, desc, d0, w, wfrom, turb, fn = _BUILDERS[name]
    d = d0 if duration_s is None else float(duration_s)
    legs = fn(d)
    return Scenario(
        name=name, vehicle=veh, description=desc, default_duration_s=d,
        wind_mps=w if wind_mps is None else wind_mps,
        wind_from_deg=wfrom if wind_from_deg is None else wind_from_deg,
        turbulence=turb if turbulence is None else turbulence,
        legs=legs, rail_start=veh == "fixedwing",
        heading_deg=300.0 if veh == "fixedwing" else 0.0,
    )
