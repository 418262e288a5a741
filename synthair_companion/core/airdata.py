"""Air data conversions: pitot differential pressure to airspeed, ISA density.

ArduPilot (AP_Airspeed): EAS = sqrt(ratio * dp) with dp in Pa and ``ratio`` the
ARSPD_RATIO calibration (default 1.9936, i.e. 2/rho0 with a small correction);
TAS = EAS * EAS2TAS, EAS2TAS = sqrt(rho0 / rho).
"""

from __future__ import annotations

import math

RHO0_KGPM3 = 1.225  # ISA sea level
P0_PA = 101_325.0
T0_K = 288.15
R_AIR = 287.05287  # J/(kg K)
#: ISA troposphere: T = T0 (p/p0)^(R L / g0), R L / g0 = 0.190263
_ISA_EXP = 0.190263


def isa_temperature_k(static_pressure_pa: float) -> float:
    """ISA temperature at the pressure altitude of ``static_pressure_pa``."""
    return T0_K * (max(static_pressure_pa, 1.0) / P0_PA) ** _ISA_EXP


def density_kgpm3(static_pressure_pa: float, temperature_k: float | None = None) -> float:
    """Air density from static pressure and (outside air) temperature, ISA if None."""
    t = temperature_k if temperature_k is not None else isa_temperature_k(static_pressure_pa)
    return static_pressure_pa / (R_AIR * t)


def eas2tas(static_pressure_pa: float, temperature_k: float | None = None) -> float:
    return math.sqrt(RHO0_KGPM3 / density_kgpm3(static_pressure_pa, temperature_k))


def pitot_eas(diff_pressure_pa: float, ratio: float) -> float:
    """Equivalent airspeed [m/s] from the pitot differential pressure (negative
    readings are noise around zero and give 0)."""
    return math.sqrt(ratio * diff_pressure_pa) if diff_pressure_pa > 0 else 0.0
