"""Force-model components of paper Section IV.

Each component returns its force [N] on the body FRD axes and the 3x3 Jacobian of
that force with respect to the body air velocity (u, v, w) [N/(m/s)]. Coefficients
are the grouped constants of the paper (``K`` terms); the VSQP values are in
``config/vsqp.toml`` (from ``shared/reference/vsqp_model.md``). ``sgn(u)u^2`` is
written ``u*|u|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from synthair_companion.models.aero import Flow

Force = tuple[float, float, float]
Jac = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]

ZERO3: Force = (0.0, 0.0, 0.0)
ZERO33: Jac = (ZERO3, ZERO3, ZERO3)


@dataclass(frozen=True, slots=True)
class Fuselage:
    """Fuselage drag Eq. 7 (F_x = K_x u|u|) and side force Eq. 9 (F_y = K_beta beta Va^2),
    or the alternative F_y = K_v v|v| when ``ky_v`` is given instead of ``ky_beta``."""

    kx: float
    ky_beta: float = 0.0
    ky_v: float = 0.0

    def force(self, u: float, v: float, w: float, fl: Flow) -> tuple[Force, Jac]:
        fx = self.kx * u * abs(u)
        dfx = (2.0 * self.kx * abs(u), 0.0, 0.0)
        fy = self.ky_beta * fl.beta_rad * fl.va2 + self.ky_v * v * abs(v)
        b, db = fl.beta_rad, fl.dbeta
        kb = self.ky_beta
        dfy = (
            kb * (db[0] * fl.va2 + b * 2.0 * u),
            kb * (db[1] * fl.va2 + b * 2.0 * v) + 2.0 * self.ky_v * abs(v),
            kb * (db[2] * fl.va2 + b * 2.0 * w),
        )
        return (fx, fy, 0.0), (dfx, dfy, ZERO3)


@dataclass(frozen=True, slots=True)
class HoverRotors:
    """Hover rotors: drag linear in cross flow, Eq. 15-16 (F_x = K_x u, F_y = K_y v),
    only while the mean hover RPM is at least ``min_rpm``; thrust Eq. 14
    (F_z = K_z RPM_mean^2, no airspeed dependence)."""

    kx: float
    ky: float
    kz: float
    min_rpm: float = 2500.0

    def force(self, u: float, v: float, w: float, rpm_mean: float) -> tuple[Force, Jac]:
        fz = self.kz * rpm_mean * rpm_mean
        if rpm_mean < self.min_rpm:
            return (0.0, 0.0, fz), ZERO33
        return (self.kx * u, self.ky * v, fz), ((self.kx, 0.0, 0.0), (0.0, self.ky, 0.0), ZERO3)


@dataclass(frozen=True, slots=True)
class Propeller:
    """Pusher or tractor propeller thrust along body x, Eq. 13:
    T = K1 RPM^2 + K2 RPM u + K3 u, zero below ``min_rpm`` (propeller idle)."""

    k1: float
    k2: float
    k3: float
    min_rpm: float = 500.0

    def force(self, u: float, v: float, w: float, rpm: float) -> tuple[Force, Jac]:
        if rpm < self.min_rpm:
            return ZERO3, ZERO33
        t = self.k1 * rpm * rpm + self.k2 * rpm * u + self.k3 * u
        return (t, 0.0, 0.0), ((self.k2 * rpm + self.k3, 0.0, 0.0), ZERO3, ZERO3)


@dataclass(frozen=True, slots=True)
class Wing:
    """Skewable wing, Eq. 27-29 in the form of vsqp_model.md:

    F_x = u|u| (Kx0 + Kx1 a + Kx2 a^2)(sin^2 L + Kx3)
    F_z = Va^2 (Kz0 + Kz1 a + Kz2 a^2)(sin^2 L + Kz3)
    F_y = Ky cos^2 L sin L u|u|

    with a the angle of attack and L the skew angle. A fixed wing is the same model at
    L = 90 deg (sin^2 L = 1, side force 0).
    """

    kx: tuple[float, float, float, float]
    kz: tuple[float, float, float, float]
    ky: float = 0.0

    def force(self, u: float, v: float, w: float, fl: Flow, skew_rad: float) -> tuple[Force, Jac]:
        a, da = fl.alpha_rad, fl.dalpha
        s2 = math.sin(skew_rad) ** 2
        kx0, kx1, kx2, kx3 = self.kx
        kz0, kz1, kz2, kz3 = self.kz
        uu = u * abs(u)
        duu = 2.0 * abs(u)
        # x axis
        sx = s2 + kx3
        cx = kx0 + kx1 * a + kx2 * a * a
        dcx = kx1 + 2.0 * kx2 * a
        fx = uu * cx * sx
        dfx = (
            sx * (duu * cx + uu * dcx * da[0]),
            sx * uu * dcx * da[1],
            sx * uu * dcx * da[2],
        )
        # z axis
        sz = s2 + kz3
        cz = kz0 + kz1 * a + kz2 * a * a
        dcz = kz1 + 2.0 * kz2 * a
        fz = fl.va2 * cz * sz
        dfz = (
            sz * (2.0 * u * cz + fl.va2 * dcz * da[0]),
            sz * (2.0 * v * cz + fl.va2 * dcz * da[1]),
            sz * (2.0 * w * cz + fl.va2 * dcz * da[2]),
        )
        # y axis
        ky = self.ky * math.cos(skew_rad) ** 2 * math.sin(skew_rad)
        fy = ky * uu
        dfy = (ky * duu, 0.0, 0.0)
        return (fx, fy, fz), (dfx, dfy, dfz)
