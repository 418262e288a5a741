"""Atmosphere for the simulator: ISA, steady wind with shear, Dryden turbulence.

Steady wind (the "mean air mass" that the truth airspeed refers to)::

    w_mean(h) = W_ref (max(h, h_min) / h_ref)^(1/7)      (power-law boundary layer)

in the direction given by the scenario (``wind_from_deg``: where it blows FROM, like
ArduPilot's WIND message), horizontal only.

Turbulence: the discrete Dryden model of Wenz & Johansen (their Eq. 11), one
first-order shaping filter per NED axis, with the MIL-F-8785C low-altitude scales
(their Eq. 12-15)::

    L_u = L_v = h / (0.177 + 0.0027 h)^1.2      L_w = h               [m, h in m]
    sigma_w = 0.1 W20                 sigma_u = sigma_v = sigma_w / (0.177 + 0.0027 h)^0.4

W20 is the wind speed at 6 m (20 ft) that sets the turbulence intensity. (Wenz &
Johansen's Eq. 14 as printed drops the 0.1 of sigma_w from sigma_u; with it,
sigma_u = 10 sigma_w at the ground, which contradicts MIL-F-8785C. We use the
MIL-spec ratio.) The intensity levels are named by W20: ``light`` 7 m/s, ``moderate``
14 m/s and ``severe`` 21 m/s. ``moderate`` at h = 50 m gives sigma_u = sigma_v =
2.2 m/s, sigma_w = 1.4 m/s, L_u = 200 m, L_w = 50 m: the "low altitude, moderate
gusts" parameters of Borup et al., Table I (2.12 / 1.4 m/s, 200 / 50 m).

Instead of the Euler step of Eq. 11 the filters are discretised exactly,

    x_{k+1} = e^{-V dt / L} x_k + sigma sqrt(1 - e^{-2 V dt / L}) n_k,   n_k ~ N(0, 1)

which has the same stationary variance sigma^2 for any dt. V is the airspeed (frozen
turbulence: the vehicle flies through the gust field), floored at 1 m/s so a hovering
vehicle still sees gusts change. h is clamped to [3, 300] m, the range of the
low-altitude model.
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.core.airdata import P0_PA, R_AIR, T0_K

G0 = 9.80665
#: ISA troposphere lapse rate [K/m].
LAPSE_K_PER_M = 0.0065

#: Turbulence intensity levels: W20 [m/s] (wind speed at 6 m that sets sigma_w).
TURBULENCE_W20_MPS: dict[str, float] = {
    "none": 0.0,
    "light": 7.0,
    "moderate": 14.0,
    "severe": 21.0,
}

#: Low-altitude model validity range [m].
H_MIN_M = 3.0
H_MAX_M = 300.0
#: Boundary-layer (power-law) exponent and the lowest height it is evaluated at [m].
SHEAR_EXPONENT = 1.0 / 7.0
SHEAR_H_MIN_M = 1.0


def isa_pressure_pa(alt_amsl_m: float) -> float:
    """ISA static pressure [Pa] at geometric altitude ``alt_amsl_m`` (troposphere)."""
    return P0_PA * (1.0 - LAPSE_K_PER_M * alt_amsl_m / T0_K) ** (G0 / (R_AIR * LAPSE_K_PER_M))


def isa_temperature_k(alt_amsl_m: float) -> float:
    return T0_K - LAPSE_K_PER_M * alt_amsl_m


def dryden_scales(h_m: float, w20_mps: float) -> tuple[float, float, float, float]:
    """(L_uv, L_w, sigma_uv, sigma_w) [m, m, m/s, m/s] at height ``h_m`` (Eq. 12-15)."""
    h = min(max(h_m, H_MIN_M), H_MAX_M)
    k = 0.177 + 0.0027 * h
    l_uv = h / k**1.2
    l_w = h
    sigma_w = 0.1 * w20_mps
    sigma_uv = sigma_w / k**0.4
    return l_uv, l_w, sigma_uv, sigma_w


class Wind:
    """Steady wind with shear plus Dryden turbulence, stepped once per physics step.

    ``speed_mps`` is the steady wind at ``ref_height_m`` above ground, blowing from
    ``from_deg`` (0 = from the north). ``turbulence`` is a level name of
    :data:`TURBULENCE_W20_MPS` or a W20 value [m/s].
    """

    def __init__(
        self,
        speed_mps: float,
        from_deg: float,
        turbulence: str | float,
        rng: np.random.Generator,
        dt_s: float,
        ref_height_m: float = 50.0,
        shear: bool = True,
        block: int = 4096,
    ):
        self.speed_mps = float(speed_mps)
        d = math.radians(from_deg)
        # "from" direction -> the vector the air moves along (towards).
        self._dir_n = -math.cos(d)
        self._dir_e = -math.sin(d)
        if isinstance(turbulence, str):
            if turbulence not in TURBULENCE_W20_MPS:
                raise ValueError(
                    f"turbulence {turbulence!r}: choose from {', '.join(TURBULENCE_W20_MPS)}"
                )
            self.w20_mps = TURBULENCE_W20_MPS[turbulence]
        else:
            self.w20_mps = float(turbulence)
        self.ref_height_m = ref_height_m
        self.shear = shear
        self.dt_s = dt_s
        self._rng = rng
        self._block = block
        self._noise = rng.standard_normal((block, 3)).tolist()
        self._i = 0
        # Start the gust field in its stationary distribution at the reference height.
        _, _, su, sw = dryden_scales(ref_height_m, self.w20_mps)
        n0 = rng.standard_normal(3)
        self.turb = [su * float(n0[0]), su * float(n0[1]), sw * float(n0[2])]

    def set_steady(self, speed_mps: float, from_deg: float) -> None:
        """Change the steady wind (the gusts go on)."""
        self.speed_mps = float(speed_mps)
        d = math.radians(from_deg)
        self._dir_n = -math.cos(d)
        self._dir_e = -math.sin(d)

    def steady(self, h_agl_m: float) -> tuple[float, float, float]:
        """Mean wind (NED, m/s) at height ``h_agl_m`` above ground."""
        w = self.speed_mps
        if self.shear and w != 0.0:
            w *= (max(h_agl_m, SHEAR_H_MIN_M) / self.ref_height_m) ** SHEAR_EXPONENT
        return (w * self._dir_n, w * self._dir_e, 0.0)

    def step(self, h_agl_m: float, airspeed_mps: float) -> tuple[float, float, float]:
        """Advance the gust filters by dt; returns the turbulence (NED, m/s)."""
        if self.w20_mps <= 0.0:
            return (0.0, 0.0, 0.0)
        l_uv, l_w, s_uv, s_w = dryden_scales(h_agl_m, self.w20_mps)
        v = max(airspeed_mps, 1.0)
        if self._i >= self._block:
            self._noise = self._rng.standard_normal((self._block, 3)).tolist()
            self._i = 0
        n = self._noise[self._i]
        self._i += 1
        t = self.turb
        a = math.exp(-v * self.dt_s / l_uv)
        b = s_uv * math.sqrt(1.0 - a * a)
        t[0] = a * t[0] + b * n[0]
        t[1] = a * t[1] + b * n[1]
        a = math.exp(-v * self.dt_s / l_w)
        t[2] = a * t[2] + s_w * math.sqrt(1.0 - a * a) * n[2]
        return (t[0], t[1], t[2])
