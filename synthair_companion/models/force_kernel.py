"""The force model's specific force and Jacobian as one compiled call (numba).

The same formulas as ``aero.flow`` and the components of ``components`` (paper Eq. 7,
9, 13-16, 27-29), written with the same operations in the same order, summed over
the components in the order of ``ForceModel.specific_force`` (fuselage, hover rotors,
propeller, wing) and divided by the mass (Eq. 30-32). A missing component adds exact
zeros. On the Python path a call costs about 13 us in object construction alone
(Flow, nested tuples); compiled it is about 1 us. Used only when numba is installed
(``HAVE_NUMBA``); ``ForceModel.specific_force_values`` is the pure-Python equivalent.
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.compiled import HAVE_NUMBA, njit
from synthair_companion.models.aero import MIN_FLOW_SPEED_MPS

#: Parameter vector layout (see :func:`pack_params`).
N_PARAMS = 27


def pack_params(model) -> np.ndarray:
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


def _specific_force_nb(prm, u, v, w, rpm_p, rpm_h, skew, out):  # pragma: no cover
    """out[0:3] = a_m [m/s^2], out[3:12] = d a_m / d(u, v, w) row-major [1/s]."""
    f = np.zeros(3)
    j = np.zeros((3, 3))
    # flow angles (aero.flow)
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
            k = 1.0 / (math.sqrt(1.0 - s * s) * va)
            db0, db1, db2 = -s * u / va * k, (1.0 - s * v / va) * k, -s * w / va * k
    if prm[2] != 0.0:  # fuselage, Eq. 7 and 9
        kx, kb, kv = prm[3], prm[4], prm[5]
        f[0] += kx * u * abs(u)
        f[1] += kb * beta * va2 + kv * v * abs(v)
        f[2] += 0.0
        j[0, 0] += 2.0 * kx * abs(u)
        j[1, 0] += kb * (db0 * va2 + beta * 2.0 * u)
        j[1, 1] += kb * (db1 * va2 + beta * 2.0 * v) + 2.0 * kv * abs(v)
        j[1, 2] += kb * (db2 * va2 + beta * 2.0 * w)
    if prm[6] != 0.0:  # hover rotors, Eq. 14-16
        fz = prm[9] * rpm_h * rpm_h
        if rpm_h < prm[10]:
            f[2] += fz
        else:
            f[0] += prm[7] * u
            f[1] += prm[8] * v
            f[2] += fz
            j[0, 0] += prm[7]
            j[1, 1] += prm[8]
    if prm[11] != 0.0 and not rpm_p < prm[15]:  # propeller, Eq. 13
        f[0] += prm[12] * rpm_p * rpm_p + prm[13] * rpm_p * u + prm[14] * u
        j[0, 0] += prm[13] * rpm_p + prm[14]
    if prm[16] != 0.0:  # wing, Eq. 27-29
        s2 = math.sin(skew) ** 2
        kx0, kx1, kx2, kx3 = prm[17], prm[18], prm[19], prm[20]
        kz0, kz1, kz2, kz3 = prm[21], prm[22], prm[23], prm[24]
        uu = u * abs(u)
        duu = 2.0 * abs(u)
        sx = s2 + kx3
        cx = kx0 + kx1 * alpha + kx2 * alpha * alpha
        dcx = kx1 + 2.0 * kx2 * alpha
        f[0] += uu * cx * sx
        j[0, 0] += sx * (duu * cx + uu * dcx * da0)
        j[0, 1] += sx * uu * dcx * da1
        j[0, 2] += sx * uu * dcx * da2
        sz = s2 + kz3
        cz = kz0 + kz1 * alpha + kz2 * alpha * alpha
        dcz = kz1 + 2.0 * kz2 * alpha
        f[2] += va2 * cz * sz
        j[2, 0] += sz * (2.0 * u * cz + va2 * dcz * da0)
        j[2, 1] += sz * (2.0 * v * cz + va2 * dcz * da1)
        j[2, 2] += sz * (2.0 * w * cz + va2 * dcz * da2)
        ky = prm[25] * math.cos(skew) ** 2 * math.sin(skew)
        f[1] += ky * uu
        j[1, 0] += ky * duu
    inv_m = 1.0 / prm[0]
    for i in range(3):
        out[i] = f[i] * inv_m
        for c in range(3):
            out[3 + 3 * i + c] = j[i, c] * inv_m


specific_force_kernel = (
    njit(cache=True, nogil=True)(_specific_force_nb) if HAVE_NUMBA else None
)
