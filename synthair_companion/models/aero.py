"""Air-relative flow angles and their gradients with respect to (u, v, w).

alpha = atan2(w, u), clamped to +-alpha_limit (vsqp_model.md: +-15 deg, because the
wing polynomial of Eq. 27-28 was only fitted on -5..15 deg); beta = asin(v / Va), its
argument clamped to [-1, 1]. Where a clamp is active the gradient is zero, which is
the exact derivative of the clamped function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Below this airspeed [m/s] the flow angles are undefined; they are taken as 0.
MIN_FLOW_SPEED_MPS = 0.5


@dataclass(frozen=True, slots=True)
class Flow:
    """Airspeed norm and flow angles with their (u, v, w) gradients."""

    va_mps: float
    va2: float
    alpha_rad: float
    beta_rad: float
    dalpha: tuple[float, float, float]
    dbeta: tuple[float, float, float]


def flow(u: float, v: float, w: float, alpha_limit_rad: float) -> Flow:
    va2 = u * u + v * v + w * w
    va = math.sqrt(va2)
    uw2 = u * u + w * w
    if uw2 > MIN_FLOW_SPEED_MPS**2:
        alpha = math.atan2(w, u)
        if abs(alpha) > alpha_limit_rad:
            alpha = math.copysign(alpha_limit_rad, alpha)
            dalpha = (0.0, 0.0, 0.0)
        else:
            dalpha = (-w / uw2, 0.0, u / uw2)
    else:
        alpha, dalpha = 0.0, (0.0, 0.0, 0.0)
    if va > MIN_FLOW_SPEED_MPS:
        s = v / va
        if abs(s) >= 1.0:
            beta, dbeta = math.copysign(math.pi / 2, s), (0.0, 0.0, 0.0)
        else:
            beta = math.asin(s)
            k = 1.0 / (math.sqrt(1.0 - s * s) * va)
            # d(v/Va)/dx = (e_v - s * x/Va) / Va
            dbeta = (-s * u / va * k, (1.0 - s * v / va) * k, -s * w / va * k)
    else:
        beta, dbeta = 0.0, (0.0, 0.0, 0.0)
    return Flow(va, va2, alpha, beta, dalpha, dbeta)
