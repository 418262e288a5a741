"""The whole-vehicle force model: specific force a = F / m (paper Eq. 5, 30-32).

The components of paper Section IV, each a force [N] on the body FRD axes as a function
of the body air velocity (u, v, w) and the actuator inputs (``sgn(u) u^2`` is written
``u|u|``; coefficients are the paper's grouped ``K`` terms, the VSQP's in
``profiles/vsqp.toml``):

* fuselage, Eq. 7 and 9: F_x = Kx u|u|, F_y = K_beta beta Va^2 (or K_v v|v|);
* hover rotors, Eq. 14-16: F_z = Kz RPM_mean^2; F_x = Kx u, F_y = Ky v only while
  RPM_mean >= min_rpm;
* propeller, Eq. 13: F_x = K1 RPM^2 + K2 RPM u + K3 u, zero below min_rpm (idle);
* skewable wing, Eq. 27-29 (vsqp_model.md form), L the skew:
  F_x = u|u| (Kx0 + Kx1 a + Kx2 a^2)(sin^2 L + Kx3),
  F_z = Va^2 (Kz0 + Kz1 a + Kz2 a^2)(sin^2 L + Kz3),
  F_y = Ky cos^2 L sin L u|u|; a fixed wing is L = 90 deg.

The flow angles: alpha = atan2(w, u) clamped to +-alpha_limit (the wing polynomial
was fitted on -5..15 deg only), beta = asin(v / Va); where a clamp is active the
gradient is zero, the exact derivative of the clamped function.

:func:`specific_force` is the one implementation, on a parameter vector
(:func:`pack_params`): compiled by numba where it can run, plain Python elsewhere.
The filter step calls it from compiled code; :meth:`ForceModel.specific_force` from
Python. tests/unit/test_jacobians.py checks its Jacobian against finite differences
and the wing against sympy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from synthair_companion.compiled import HELPERS, jit_together

#: Below this airspeed [m/s] the flow angles are undefined; they are taken as 0.
MIN_FLOW_SPEED_MPS = 0.5
#: Parameter vector length (see :func:`pack_params`).
N_PARAMS = 27


@dataclass(frozen=True, slots=True)
class ModelInputs:
    """Actuator inputs of the force model (paper Eq. 34: omega_p, omega_h, Lambda)."""

    pusher_rpm: float = 0.0
    hover_rpm: float = 0.0
    skew_rad: float = math.pi / 2


@dataclass(frozen=True, slots=True)
class Fuselage:
    """Eq. 7 and 9; ``ky_v`` instead of ``ky_beta`` for F_y = K_v v|v|."""

    kx: float
    ky_beta: float = 0.0
    ky_v: float = 0.0


@dataclass(frozen=True, slots=True)
class HoverRotors:
    """Eq. 14-16; the cross-flow drag only while the mean RPM is at least ``min_rpm``."""

    kx: float
    ky: float
    kz: float
    min_rpm: float = 2500.0


@dataclass(frozen=True, slots=True)
class Propeller:
    """Eq. 13, along body x; zero below ``min_rpm``."""

    k1: float
    k2: float
    k3: float
    min_rpm: float = 500.0


@dataclass(frozen=True, slots=True)
class Wing:
    """Eq. 27-29: [K0, K1, K2, K3] for x and z, and Ky."""

    kx: tuple[float, float, float, float]
    kz: tuple[float, float, float, float]
    ky: float = 0.0


def specific_force(prm, u, v, w, rpm_p, rpm_h, skew, out):
    """out[0:3] = a_m = F / m [m/s^2], out[3:12] = d a_m / d(u, v, w) row-major [1/s]
    (Eq. 30-32), the components summed in the order fuselage, hover rotors, propeller,
    wing; a component the vehicle lacks (``prm`` flag 0) adds nothing."""
    fx = fy = fz = 0.0
    j00 = j01 = j02 = j10 = j11 = j12 = j20 = j21 = j22 = 0.0
    va2 = u * u + v * v + w * w
    va = math.sqrt(va2)
    uw2 = u * u + w * w
    alpha = 0.0
    da0 = da1 = da2 = 0.0
    if uw2 > MIN_FLOW_SPEED_MPS**2:
        alpha = math.atan2(w, u)
        if abs(alpha) > prm[1]:
            alpha = math.copysign(prm[1], alpha)
        else:
            da0, da2 = -w / uw2, u / uw2
    beta = 0.0
    db0 = db1 = db2 = 0.0
    if va > MIN_FLOW_SPEED_MPS:
        s = v / va
        if abs(s) >= 1.0:
            beta = math.copysign(math.pi / 2, s)
        else:
            beta = math.asin(s)
            # d(v/Va)/dx = (e_v - s x/Va) / Va, d asin(s)/ds = 1 / sqrt(1 - s^2)
            k = 1.0 / (math.sqrt(1.0 - s * s) * va)
            db0, db1, db2 = -s * u / va * k, (1.0 - s * v / va) * k, -s * w / va * k
    if prm[2] != 0.0:  # fuselage, Eq. 7 and 9
        kx, kb, kv = prm[3], prm[4], prm[5]
        fx += kx * u * abs(u)
        fy += kb * beta * va2 + kv * v * abs(v)
        j00 += 2.0 * kx * abs(u)
        j10 += kb * (db0 * va2 + beta * 2.0 * u)
        j11 += kb * (db1 * va2 + beta * 2.0 * v) + 2.0 * kv * abs(v)
        j12 += kb * (db2 * va2 + beta * 2.0 * w)
    if prm[6] != 0.0:  # hover rotors, Eq. 14-16
        fz += prm[9] * rpm_h * rpm_h
        if not rpm_h < prm[10]:
            fx += prm[7] * u
            fy += prm[8] * v
            j00 += prm[7]
            j11 += prm[8]
    if prm[11] != 0.0 and not rpm_p < prm[15]:  # propeller, Eq. 13
        fx += prm[12] * rpm_p * rpm_p + prm[13] * rpm_p * u + prm[14] * u
        j00 += prm[13] * rpm_p + prm[14]
    if prm[16] != 0.0:  # wing, Eq. 27-29
        s2 = math.sin(skew) ** 2
        kx0, kx1, kx2, kx3 = prm[17], prm[18], prm[19], prm[20]
        kz0, kz1, kz2, kz3 = prm[21], prm[22], prm[23], prm[24]
        uu = u * abs(u)
        duu = 2.0 * abs(u)
        sx = s2 + kx3
        cx = kx0 + kx1 * alpha + kx2 * alpha * alpha
        dcx = kx1 + 2.0 * kx2 * alpha
        fx += uu * cx * sx
        j00 += sx * (duu * cx + uu * dcx * da0)
        j01 += sx * uu * dcx * da1
        j02 += sx * uu * dcx * da2
        sz = s2 + kz3
        cz = kz0 + kz1 * alpha + kz2 * alpha * alpha
        dcz = kz1 + 2.0 * kz2 * alpha
        fz += va2 * cz * sz
        j20 += sz * (2.0 * u * cz + va2 * dcz * da0)
        j21 += sz * (2.0 * v * cz + va2 * dcz * da1)
        j22 += sz * (2.0 * w * cz + va2 * dcz * da2)
        ky = prm[25] * math.cos(skew) ** 2 * math.sin(skew)
        fy += ky * uu
        j10 += ky * duu
    inv_m = 1.0 / prm[0]
    out[0], out[1], out[2] = fx * inv_m, fy * inv_m, fz * inv_m
    out[3], out[4], out[5] = j00 * inv_m, j01 * inv_m, j02 * inv_m
    out[6], out[7], out[8] = j10 * inv_m, j11 * inv_m, j12 * inv_m
    out[9], out[10], out[11] = j20 * inv_m, j21 * inv_m, j22 * inv_m


_JIT = jit_together(globals(), ("specific_force",),  # live: from ekf_step only
                    entries={"specific_force": "float64[::1]" + ", float64" * 6
                             + ", float64[::1]"})
HELPERS.update(_JIT.values())  # numba's warm-up (service/warmup.py) need not reach it
#: :func:`specific_force` as Python calls it: compiled, or the plain function
specific_force_kernel = _JIT.get("specific_force", specific_force)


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

    @property
    def params(self) -> np.ndarray:
        """The parameter vector of :func:`specific_force` (a fresh copy)."""
        return pack_params(self)

    def specific_force(
        self, vel_body_mps: tuple[float, float, float], inputs: ModelInputs
    ) -> tuple[np.ndarray, np.ndarray]:
        """Predicted accelerometer specific force [m/s^2] (body FRD) and its 3x3
        Jacobian with respect to (u, v, w) [1/s]."""
        out = np.empty(12)
        u, v, w = (float(c) for c in vel_body_mps)
        specific_force_kernel(self.params, u, v, w, float(inputs.pusher_rpm),
                              float(inputs.hover_rpm), float(inputs.skew_rad), out)
        return out[:3].copy(), out[3:].reshape(3, 3).copy()


def pack_params(model: ForceModel) -> np.ndarray:
    """[mass, alpha_limit, has_fus, kx, ky_beta, ky_v, has_hov, kx, ky, kz, min_rpm,
    has_prop, k1, k2, k3, min_rpm, has_wing, kx0..kx3, kz0..kz3, ky]."""
    p = np.zeros(N_PARAMS)
    p[0], p[1] = model.mass_kg, model.alpha_limit_rad
    if model.fuselage is not None:
        f = model.fuselage
        p[2:6] = (1.0, f.kx, f.ky_beta, f.ky_v)
    if model.hover is not None:
        h = model.hover
        p[6:11] = (1.0, h.kx, h.ky, h.kz, h.min_rpm)
    if model.propeller is not None:
        q = model.propeller
        p[11:16] = (1.0, q.k1, q.k2, q.k3, q.min_rpm)
    if model.wing is not None:
        w = model.wing
        p[16] = 1.0
        p[17:21] = w.kx
        p[21:25] = w.kz
        p[25] = w.ky
    return p


def build_force_model(profile_model, mass_kg: float) -> ForceModel | None:
    """ForceModel from a profile's ``[model]`` section (settings.profile.ModelSection)."""
    if profile_model is None:
        return None
    m = profile_model
    fus = (Fuselage(kx=m.fuselage.kx, ky_beta=m.fuselage.ky_beta, ky_v=m.fuselage.ky_v)
           if m.fuselage else None)
    hov = (HoverRotors(kx=m.hover.kx, ky=m.hover.ky, kz=m.hover.kz, min_rpm=m.hover.min_rpm)
           if m.hover else None)
    prop = (Propeller(k1=m.propeller.k1, k2=m.propeller.k2, k3=m.propeller.k3,
                      min_rpm=m.propeller.min_rpm) if m.propeller else None)
    wing = Wing(kx=tuple(m.wing.kx), kz=tuple(m.wing.kz), ky=m.wing.ky) if m.wing else None
    return ForceModel(mass_kg=mass_kg, fuselage=fus, hover=hov, propeller=prop, wing=wing,
                      alpha_limit_rad=math.radians(m.alpha_limit_deg), axes=tuple(m.fuse_axes))
