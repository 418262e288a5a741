"""Every Jacobian against finite differences (and the wing terms against sympy)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from conftest import fd_jacobian
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from synthair_companion.core import ekf_step as E
from synthair_companion.core.ekf import AirDataEkf, Noise, rotation_integrals, skew3
from synthair_companion.core.frames import dcm_body_to_ned
from synthair_companion.models import ModelInputs, build_force_model
from synthair_companion.models.force_model import N_PARAMS, specific_force
from synthair_companion.settings.profile import load_profile

RNG = np.random.default_rng(7)


def _states(n):
    """Air velocities away from the clamp edges and the thresholds' discontinuities."""
    out = []
    while len(out) < n:
        u = RNG.uniform(3.0, 30.0)
        v = RNG.uniform(-4.0, 4.0)
        w = RNG.uniform(-0.2, 0.2) * u
        a = math.atan2(w, u)
        if abs(abs(a) - math.radians(15)) < 0.01:
            continue
        out.append((u, v, w))
    return out


@pytest.mark.parametrize("name", ["vsqp", "quadplane", "fixedwing"])
def test_force_model_jacobian_matches_finite_differences(name):
    prof = load_profile(name)
    model = build_force_model(prof.model, prof.vehicle.mass_kg)
    for vel in _states(60):
        inputs = ModelInputs(
            pusher_rpm=RNG.uniform(600, 9000),
            hover_rpm=RNG.choice([0.0, RNG.uniform(3000, 5000)]),
            skew_rad=RNG.uniform(0.05, math.pi / 2) if prof.has_skew_input else math.pi / 2,
        )
        _, jac = model.specific_force(vel, inputs)
        fd = fd_jacobian(lambda x, inp=inputs: model.specific_force(tuple(x), inp)[0], vel)
        np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-7)


def _flow_only(alpha_limit_rad: float) -> np.ndarray:
    """A force model whose only component is a fuselage with unit side-force gain on
    beta Va^2 (F_y = beta Va^2, unit mass), to read beta and its gradient."""
    prm = np.zeros(N_PARAMS)
    prm[0], prm[1] = 1.0, alpha_limit_rad
    prm[2], prm[4] = 1.0, 1.0
    return prm


def test_flow_angle_gradients():
    """beta = asin(v / Va) and its gradient, through F_y = beta Va^2."""
    prm, out = _flow_only(math.radians(15)), np.empty(12)

    def fy(x):
        specific_force(prm, *x, 0.0, 0.0, 0.0, out)
        return [out[1]]

    for u, v, w in _states(50):
        specific_force(prm, u, v, w, 0.0, 0.0, 0.0, out)
        # F_y reaches 100 N: central differences carry ~1e-8 of round-off
        np.testing.assert_allclose(out[6:9], fd_jacobian(fy, (u, v, w))[0], rtol=1e-6,
                                   atol=1e-6)


def test_wing_model_against_sympy():
    """The wing forces and their gradients, derived symbolically (Eq. 27-29)."""
    u, v, w, lam = sp.symbols("u v w Lambda", real=True)
    k = sp.symbols("kx0:4 kz0:4 ky", real=True)
    kx, kz, ky = k[0:4], k[4:8], k[8]
    alpha = sp.atan2(w, u)
    va2 = u**2 + v**2 + w**2
    uu = u * sp.Abs(u)
    fx = uu * (kx[0] + kx[1] * alpha + kx[2] * alpha**2) * (sp.sin(lam) ** 2 + kx[3])
    fz = va2 * (kz[0] + kz[1] * alpha + kz[2] * alpha**2) * (sp.sin(lam) ** 2 + kz[3])
    fy = ky * sp.cos(lam) ** 2 * sp.sin(lam) * uu
    exprs = sp.Matrix([fx, fy, fz])
    jac = exprs.jacobian([u, v, w])
    fn = sp.lambdify((u, v, w, lam, *k), (exprs, jac), "numpy")
    vals = (-0.0047, 0.18, 0.67, -0.072, -0.11, -1.30, 0.22, 0.03, 0.08)
    prm = np.zeros(N_PARAMS)  # the wing alone, unit mass, alpha unclamped below 89 deg
    prm[0], prm[1], prm[16] = 1.0, math.radians(89.0), 1.0
    prm[17:26] = vals
    out = np.empty(12)
    for uvw in _states(30):
        lam_v = RNG.uniform(0.1, math.pi / 2)
        f_sym, j_sym = fn(*uvw, lam_v, *vals)
        specific_force(prm, *uvw, 0.0, 0.0, lam_v, out)
        np.testing.assert_allclose(out[:3], np.array(f_sym, float).ravel(), rtol=1e-9,
                                   atol=1e-12)
        np.testing.assert_allclose(out[3:].reshape(3, 3), np.array(j_sym, float), rtol=1e-9,
                                   atol=1e-12)


def test_rotation_integrals_are_exact():
    for _ in range(50):
        gyro = tuple(RNG.uniform(-3, 3, 3))
        dt = RNG.choice([0.004, 0.04, 0.1, 0.4])
        phi, gam = rotation_integrals(gyro, dt)
        k = skew3(gyro)
        np.testing.assert_allclose(phi, expm(-k * dt), atol=1e-12)
        sol = solve_ivp(lambda s, y, k=k: expm(-k * s).ravel(), (0, dt), np.zeros(9), rtol=1e-11,
                        atol=1e-13)
        np.testing.assert_allclose(gam, sol.y[:, -1].reshape(3, 3), atol=1e-9)
    # the small-angle series branch
    phi, gam = rotation_integrals((1e-5, -2e-5, 1e-5), 0.04)
    k = skew3((1e-5, -2e-5, 1e-5))
    np.testing.assert_allclose(phi, expm(-k * 0.04), atol=1e-14)


def _noise():
    p = load_profile("vsqp").noise
    return Noise(np.array(p.q_accel), np.array(p.q_gyro), np.array(p.q_wind),
                 np.array(p.r_gnss), np.array(p.r_accel_model), None, 25.0)


def test_prediction_jacobian_is_the_state_transition():
    """F used for P (Eq. 52) equals d x_{k+1} / d x_k of the discrete prediction."""
    ekf = AirDataEkf(_noise())
    r_eb = dcm_body_to_ned(0.3, -0.1, 2.0)
    accel = np.array((0.4, -0.2, -9.5))
    gyro = (0.5, -0.3, 0.8)

    def step(x):
        ekf.x = np.array(x, float)
        ekf.P = np.zeros((6, 6))
        ekf.predict(0.04, accel, gyro, r_eb)
        return ekf.x.copy()

    x0 = np.array((20.0, 1.0, 2.0, 3.0, -4.0, 0.2))
    fd = fd_jacobian(step, x0)
    phi, _ = rotation_integrals(gyro, 0.04)
    f = np.eye(6)
    f[:3, :3] = phi
    np.testing.assert_allclose(fd, f, atol=1e-8)


@pytest.mark.parametrize("gusts", [False, True])
def test_gnss_rows_are_the_measurement_jacobian(gusts):
    """The GNSS rows the step fuses: H = d h / d x of h = R_Eb v + mu (+ g), read as
    the innovation y = z - h(x) (a fix of age 0) against finite differences."""
    n = 8 if gusts else 6
    ekf = AirDataEkf(Noise(*(np.full(3, 1e-3),) * 5, None, 25.0, gust_sigma_mps=2.0),
                     gust_axes=(0, 1) if gusts else ())
    r_eb = dcm_body_to_ned(-0.2, 0.1, -1.0)
    inp = np.zeros(E.N_INP)
    inp[E.I_R:E.I_R + 9] = np.asarray(r_eb).ravel()
    inp[E.I_VEL:E.I_VEL + 3] = (15.0, -3.0, 1.0)
    gh, gy, gr = np.zeros((3, n)), np.empty(3), np.empty(3)
    gc = np.empty(3, dtype=np.int64)

    def y(x):
        E.gnss_rows(np.asarray(x, float), ekf.P, ekf.consts, inp, 0.0, 0.0, 0.0, gh, gy, gr,
                    gc)
        return -gy.copy()

    x0 = np.array((18.0, -1.0, 1.5, 2.0, 1.0, 0.0, 0.7, -0.4)[:n])
    fd = fd_jacobian(y, x0)
    assert E.gnss_rows(x0, ekf.P, ekf.consts, inp, 0.0, 0.0, 0.0, gh, gy, gr, gc) == 3
    np.testing.assert_allclose(gh, fd, atol=1e-8)
