"""The whole-vehicle force model: specific force a = F / m (paper Eq. 5, 30-32)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from synthair_companion.models.aero import flow
from synthair_companion.models.components import Fuselage, HoverRotors, Propeller, Wing


@dataclass(frozen=True, slots=True)
class ModelInputs:
    """Actuator inputs of the force model (paper Eq. 34: omega_p, omega_h, Lambda)."""

    pusher_rpm: float = 0.0
    hover_rpm: float = 0.0
    skew_rad: float = math.pi / 2


@dataclass(frozen=True)
class ForceModel:
    """Sum of components. ``axes`` says which specific-force axes the model predicts
    well enough to be fused as measurements (Eq. 30-32); an axis with no modelled
    component is left out rather than fused as "zero force"."""

    mass_kg: float
    fuselage: Fuselage | None = None
    hover: HoverRotors | None = None
    propeller: Propeller | None = None
    wing: Wing | None = None
    alpha_limit_rad: float = math.radians(15.0)
    axes: tuple[bool, bool, bool] = field(default=(True, True, True))

    def specific_force(
        self, vel_body_mps: tuple[float, float, float], inputs: ModelInputs
    ) -> tuple[np.ndarray, np.ndarray]:
        """Predicted accelerometer specific force [m/s^2] (body FRD) and its 3x3
        Jacobian with respect to (u, v, w) [1/s]."""
        u, v, w = vel_body_mps
        fl = flow(u, v, w, self.alpha_limit_rad)
        f = np.zeros(3)
        j = np.zeros((3, 3))
        if self.fuselage is not None:
            ff, jf = self.fuselage.force(u, v, w, fl)
            f += ff
            j += jf
        if self.hover is not None:
            ff, jf = self.hover.force(u, v, w, inputs.hover_rpm)
            f += ff
            j += jf
        if self.propeller is not None:
            ff, jf = self.propeller.force(u, v, w, inputs.pusher_rpm)
            f += ff
            j += jf
        if self.wing is not None:
            ff, jf = self.wing.force(u, v, w, fl, inputs.skew_rad)
            f += ff
            j += jf
        inv_m = 1.0 / self.mass_kg
        return f * inv_m, j * inv_m

    def specific_force_values(
        self, u: float, v: float, w: float, pusher_rpm: float, hover_rpm: float,
        skew_rad: float,
    ) -> tuple[list[float], list[list[float]]]:
        """:meth:`specific_force` on Python floats (the filter's hot path): the same
        sums in the same order, so the same numbers, without numpy's per-call cost."""
        fl = flow(u, v, w, self.alpha_limit_rad)
        parts = []
        if self.fuselage is not None:
            parts.append(self.fuselage.force(u, v, w, fl))
        if self.hover is not None:
            parts.append(self.hover.force(u, v, w, hover_rpm))
        if self.propeller is not None:
            parts.append(self.propeller.force(u, v, w, pusher_rpm))
        if self.wing is not None:
            parts.append(self.wing.force(u, v, w, fl, skew_rad))
        fx = fy = fz = 0.0
        j00 = j01 = j02 = j10 = j11 = j12 = j20 = j21 = j22 = 0.0
        for (px, py, pz), ((a00, a01, a02), (a10, a11, a12), (a20, a21, a22)) in parts:
            fx += px
            fy += py
            fz += pz
            j00 += a00
            j01 += a01
            j02 += a02
            j10 += a10
            j11 += a11
            j12 += a12
            j20 += a20
            j21 += a21
            j22 += a22
        k = 1.0 / self.mass_kg
        return ([fx * k, fy * k, fz * k],
                [[j00 * k, j01 * k, j02 * k], [j10 * k, j11 * k, j12 * k],
                 [j20 * k, j21 * k, j22 * k]])


def build_force_model(profile_model, mass_kg: float) -> ForceModel | None:
    """ForceModel from a profile's ``[model]`` section (settings.profile.ModelSection)."""
    if profile_model is None:
        return None
    m = profile_model
    fus = (
        Fuselage(kx=m.fuselage.kx, ky_beta=m.fuselage.ky_beta, ky_v=m.fuselage.ky_v)
        if m.fuselage
        else None
    )
    hov = (
        HoverRotors(kx=m.hover.kx, ky=m.hover.ky, kz=m.hover.kz, min_rpm=m.hover.min_rpm)
        if m.hover
        else None
    )
    prop = (
        Propeller(k1=m.propeller.k1, k2=m.propeller.k2, k3=m.propeller.k3,
                  min_rpm=m.propeller.min_rpm)
        if m.propeller
        else None
    )
    wing = Wing(kx=tuple(m.wing.kx), kz=tuple(m.wing.kz), ky=m.wing.ky) if m.wing else None
    return ForceModel(
        mass_kg=mass_kg,
        fuselage=fus,
        hover=hov,
        propeller=prop,
        wing=wing,
        alpha_limit_rad=math.radians(m.alpha_limit_deg),
        axes=tuple(m.fuse_axes),
    )
