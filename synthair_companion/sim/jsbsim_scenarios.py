"""The JSBSim flights' scenarios, ``jsbsim-loiter`` and ``jsbsim-straight``: aircraft,
atmosphere and flight plan of each (flown by ``jsbsim_flight``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class JsbsimScenario:
    """A JSBSim flight: aircraft, atmosphere, flight plan (SI, degrees where named)."""

    name: str
    description: str
    plan: str  # "loiter" | "straight"
    default_duration_s: float = 300.0
    aircraft: str = "c172x"
    wind_mps: float = 8.0
    wind_from_deg: float = 120.0
    turbulence: str = "moderate"
    #: Commanded true airspeed [m/s] and height above ground [m] (below 1000 ft).
    airspeed_mps: float = 41.0
    alt_agl_m: float = 250.0
    heading_deg: float = 300.0
    #: Loiter bank [deg] (positive: right, clockwise circles).
    bank_deg: float = 30.0
    #: Straight plan: length of the straight legs [m] between the 180 deg turns.
    leg_m: float = 4000.0
    #: Home latitude, longitude [deg] and altitude AMSL [m] (terrain at sea level).
    home: tuple[float, float, float] = (52.0, 4.37, 0.0)


JSBSIM_SCENARIOS: dict[str, JsbsimScenario] = {
    s.name: s for s in (
        JsbsimScenario("jsbsim-loiter", "JSBSim c172x: trimmed start at 250 m, 80 kt, "
                       "constant 30 deg bank circles (good excitation) in 8 m/s wind",
                       "loiter"),
        JsbsimScenario("jsbsim-straight", "JSBSim c172x: trimmed start at 250 m, 80 kt, "
                       "4 km straight legs joined by 180 deg turns (low excitation) in "
                       "8 m/s wind", "straight", turbulence="light"),
    )
}


def is_jsbsim_scenario(name: str) -> bool:
    return name in JSBSIM_SCENARIOS


def jsbsim_scenario_help() -> str:
    return "\n".join(
        f"  {s.name:<19} {s.description} (default {s.default_duration_s:g} s, wind "
        f"{s.wind_mps:g} m/s, {s.turbulence} turbulence)" for s in JSBSIM_SCENARIOS.values()
    )
