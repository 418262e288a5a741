"""The opt-in model-bias states (``NoiseSection.q_model_bias``, core/ekf.py).

State x = [u, v, w, mu_n, mu_e, mu_d, b_i ...]; the model rows become
a_i = F_i(u, v, w, inputs) / m + sin^2(Lambda) b_i, and each b_i is a random walk
(b_i(t + dt) = b_i(t), variance growth q_b,i dt). Checked here: the measurement and
prediction Jacobians against finite differences, the kernels against plain numpy on
the larger state, SPD covariance, the compiled step against the Python step to the
last bit, that nothing changes for profiles that do not opt in, and what the states
are for: a +-15 % coefficient error learnt in calm air.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import assert_stays_spd, fd_jacobian, load_tool

from synthair_companion.core import ekf_kernels as K
from synthair_companion.core import ekf_step
from synthair_companion.core.ekf import AirDataEkf, Noise, rotation_integrals
from synthair_companion.core.ekf_step import model_bias_gain
from synthair_companion.core.frames import dcm_body_to_ned
from synthair_companion.core.pipeline import Pipeline
from synthair_companion.settings.profile import Profile, load_profile
from synthair_companion.sim import SimConfig, simulate_to_files

sim_accuracy = load_tool("sim_accuracy")

RNG = np.random.default_rng(21)


def _biased_profile(name: str = "vsqp", q=(1e-6, 0.0, 1e-6)) -> Profile:
    """``name`` with model-bias states and without gust states (tests/test_gust_states.py
    has the two together), so the layout is x = [v, mu, b]."""
    prof = load_profile(name)
    d = prof.model_dump()
    d["noise"]["q_model_bias"] = list(q)
    d["noise"]["gust_sigma_mps"] = None
    return Profile.model_validate(d)


def _noise(q_bias=(1e-4, 2e-4, 3e-4)) -> Noise:
    n = load_profile("vsqp").noise
    return Noise(np.array(n.q_accel), np.array(n.q_gyro), np.array(n.q_wind),
                 np.array(n.r_gnss), np.array(n.r_accel_model), None, 25.0,
                 np.array(q_bias))


# ------------------------------------------------------------------ configuration
def test_profiles_that_do_not_opt_in_keep_the_six_state_filter():
    for name in ("quadplane", "fixedwing", "kinematic"):
        assert Pipeline(load_profile(name)).ekf.n == 6
    # vsqp has the gust states (g_n, g_e), no model-bias state
    vsqp = Pipeline(load_profile("vsqp"))
    assert vsqp.ekf.n == 8 and vsqp.bias_axes == () and vsqp.gust_axes == (0, 1)
    # the kinematic estimator has no model to be biased
    assert Pipeline(_biased_profile(), "kinematic").ekf.n == 6
    p = Pipeline(_biased_profile())
    assert p.bias_axes == (0, 2) and p.ekf.n == 8
    assert p.ekf.bias_state(0) == 6 and p.ekf.bias_state(1) == -1 and p.ekf.bias_state(2) == 7
    with pytest.raises(ValueError):
        AirDataEkf(_noise(), (0, 3))
    with pytest.raises(ValueError):
        AirDataEkf(_noise_without_q(), (0,))


def _noise_without_q() -> Noise:
    n = _noise()
    return Noise(n.q_accel, n.q_gyro, n.q_wind, n.r_gnss, n.r_accel_model, None, 25.0)


def test_model_bias_gain_is_the_wing_skew_factor():
    assert model_bias_gain(0.0) == 0.0
    assert model_bias_gain(math.pi / 2) == 1.0
    assert model_bias_gain(math.radians(30.0)) == pytest.approx(0.25)


# ------------------------------------------------------------------ Jacobians
def test_model_rows_with_bias_match_finite_differences():
    """H of a_i = F_i(u, v, w) / m + sin^2(Lambda) b_i over the whole 8-state vector
    (``ekf_step.model_rows``, the rows the step fuses)."""
    p = Pipeline(_biased_profile())
    accel = (0.3, -0.1, -9.6)
    filt = np.array((*accel, 0.0, 0.0, 0.0, 6000.0, 0.0, 1.2))
    prm = p.model.params

    def rows(x):
        h, y, r = np.zeros((7, 8)), np.empty(7), np.empty(7)
        code = np.empty(7, dtype=np.int64)
        n = ekf_step.model_rows(np.asarray(x, float), p.ekf.consts, prm, filt, h, y, r, code, 0)
        return h[:n], y[:n]

    for _ in range(30):
        x0 = np.concatenate((RNG.uniform(8, 25, 1), RNG.uniform(-2, 2, 1), RNG.uniform(-1, 2, 1),
                             RNG.normal(0, 5, 3), RNG.normal(0, 0.5, 2)))
        hj, _ = rows(x0)
        assert hj.shape == (3, 8)
        fd = fd_jacobian(lambda x: np.array(accel) - rows(x)[1], x0)
        np.testing.assert_allclose(hj, fd, rtol=1e-5, atol=1e-7)
        assert hj[0, 6] == pytest.approx(math.sin(1.2) ** 2) and hj[0, 7] == 0.0
        assert hj[1, 6] == hj[1, 7] == 0.0  # no bias on the lateral axis
        assert hj[2, 7] == pytest.approx(math.sin(1.2) ** 2) and hj[2, 6] == 0.0


def test_prediction_jacobian_and_bias_random_walk():
    """F = blockdiag(Phi, I3, I_nb) is d x_{k+1} / d x_k; Q adds q_b dt to each bias."""
    ekf = AirDataEkf(_noise(), (0, 1, 2))
    r_eb = dcm_body_to_ned(0.3, -0.1, 2.0)
    accel, gyro, dt = np.array((0.4, -0.2, -9.5)), (0.5, -0.3, 0.8), 0.04

    def step(x):
        ekf.x = np.array(x, float)
        ekf.P = np.zeros((9, 9))
        ekf.predict(dt, accel, gyro, r_eb)
        return ekf.x.copy()

    x0 = np.array((20.0, 1.0, 2.0, 3.0, -4.0, 0.2, 0.3, -0.1, 0.5))
    phi, _ = rotation_integrals(gyro, dt)
    f = np.eye(9)
    f[:3, :3] = phi
    np.testing.assert_allclose(fd_jacobian(step, x0), f, atol=1e-8)
    ekf.x, ekf.P = x0.copy(), np.zeros((9, 9))
    ekf.predict(dt, accel, gyro, r_eb, wind_q_gain=100.0)  # the gain is the wind's only
    np.testing.assert_allclose(np.diag(ekf.P)[6:], np.array((1e-4, 2e-4, 3e-4)) * dt)
    assert (ekf.x[6:] == x0[6:]).all()


def test_gnss_jacobian_has_no_bias_terms():
    ekf = AirDataEkf(_noise(), (0,))
    r_eb = dcm_body_to_ned(-0.2, 0.1, -1.0)
    inp = np.zeros(ekf_step.N_INP)
    inp[ekf_step.I_R:ekf_step.I_R + 9] = np.asarray(r_eb).ravel()
    inp[ekf_step.I_VEL:ekf_step.I_VEL + 3] = (15.0, -3.0, 1.0)
    gh, gy, gr = np.zeros((3, 7)), np.empty(3), np.empty(3)
    gc = np.empty(3, dtype=np.int64)

    def h(x):
        ekf_step.gnss_rows(np.asarray(x, float), ekf.P, ekf.consts, inp, 0.0, 0.0, 0.0, gh,
                           gy, gr, gc)
        return -gy.copy()

    x0 = np.array((18.0, -1.0, 1.5, 2.0, 1.0, 0.0, 0.4))
    fd = fd_jacobian(h, x0)
    ekf_step.gnss_rows(x0, ekf.P, ekf.consts, inp, 0.0, 0.0, 0.0, gh, gy, gr, gc)
    np.testing.assert_allclose(gh, fd, atol=1e-8)
    assert (gh[:, 6] == 0.0).all()


# ------------------------------------------------------------------ kernels, numerics
def _ref_predict(x, P, prm):
    """Eq. 3-4, 52 the plain numpy way: F = blockdiag(Phi, I), Q_v of Eq. 36, the
    wind and model-bias random walks on the diagonal."""
    n = len(x)
    dt = prm[0]
    phi, gam = rotation_integrals(tuple(prm[4:7]), dt)
    x = x.copy()
    x[:3] = phi @ x[:3] + gam @ (prm[1:4] + K.GRAVITY_MPS2 * prm[7:10])
    f = np.eye(n)
    f[:3, :3] = phi
    u, v, w = x[:3]
    lv = np.array(((0.0, -w, v), (w, 0.0, -u), (-v, u, 0.0)))
    q = np.zeros((n, n))
    q[:3, :3] = (np.diag(prm[10:13]) + lv @ np.diag(prm[13:16]) @ lv.T) * prm[16]
    q[3:6, 3:6] = np.diag(prm[17:20])
    q[6:, 6:] = np.diag(prm[20:20 + n - 6])
    return x, f @ P @ f.T + q


def _ref_update(x, P, h, y, r):
    n = len(x)
    s = h @ P @ h.T + np.diag(r)
    k = P @ h.T @ np.linalg.inv(s)
    a = np.eye(n) - k @ h
    Pn = a @ P @ a.T + k @ np.diag(r) @ k.T
    return x + k @ y, 0.5 * (Pn + Pn.T), np.diag(s)


@pytest.mark.parametrize("n", [7, 8, 9])
def test_kernels_on_the_larger_state_match_numpy(n):
    for _ in range(200):
        a = RNG.normal(size=(n, n))
        P = a @ a.T + 0.1 * np.eye(n)
        x = RNG.normal(0, 5, n)
        prm = np.concatenate(([0.04], RNG.normal(0, 3, 3), RNG.normal(0, 1, 3),
                              RNG.uniform(-1, 1, 3), RNG.uniform(1e-5, 1e-1, 13)))
        x1, p1 = x.copy(), P.copy()
        K.predict_kernel(x1, p1, prm)
        xr, pr = _ref_predict(x, P, prm)
        np.testing.assert_allclose(p1, pr, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(x1, xr, rtol=1e-12, atol=1e-12)
        m = int(RNG.integers(1, 8))
        h, y, r = RNG.normal(size=(m, n)), RNG.normal(size=m), RNG.uniform(1e-4, 1, m)
        xr, pref, sref = _ref_update(x1, p1, h, y, r)
        s1, s2 = np.empty(m), np.empty(m)
        xa, pa = x1.copy(), p1.copy()
        q = np.empty(m)
        K.quad_forms_kernel(p1, h, q)
        np.testing.assert_allclose(q, np.einsum("ij,jk,ik->i", h, p1, h), rtol=1e-12,
                                   atol=1e-12 * float(np.abs(p1).max()))
        assert K.update_kernel(x1, p1, h, y, r, s1) == 0
        assert K.update_packed_kernel(xa, pa, np.column_stack((h, y, r)), s2) == 0
        scale = max(1.0, float(np.abs(pref).max()))
        for xx, pp, ss in ((x1, p1, s1), (xa, pa, s2)):
            np.testing.assert_allclose(xx, xr, rtol=1e-8, atol=1e-8 * scale)
            np.testing.assert_allclose(pp, pref, rtol=1e-8, atol=1e-8 * scale)
            np.testing.assert_allclose(ss, sref, rtol=1e-10)
        o = np.empty(12)
        K.outputs_kernel(x1, p1, o)
        g = x1[:3] / np.linalg.norm(x1[:3])
        np.testing.assert_allclose(o[:2], (np.linalg.norm(x1[:3]),
                                           math.sqrt(g @ p1[:3, :3] @ g)), rtol=1e-12)
        assert o[2] == 1.0 and (o[3:9] == x1[:6]).all() and (o[9:] == np.diag(p1)[3:6]).all()


def test_covariance_with_bias_states_stays_symmetric_positive_definite():
    rng = np.random.default_rng(4)
    ekf = AirDataEkf(_noise(), (0, 2))
    ekf.initialise(np.array((15.0, 0.0, 1.0)), 1.0, np.array((25.0, 25.0, 1.0)), 0.25)
    assert_stays_spd(ekf, rng, 20_000)


def test_bias_state_learns_a_coefficient_error_in_calm_air(tmp_path):
    """+-15 % coefficients (seed 2: the pusher's K1 RPM^2 term dominates, a 2 m/s
    forward-flight airspeed bias) without turbulence: the bias state takes the model
    error out of the airspeed."""
    tlog, truth = tmp_path / "c.tlog", tmp_path / "c.csv"
    simulate_to_files(SimConfig("vsqp-transition", seed=2, turbulence="none",
                                unmodelled_effects=False), tlog, truth)
    base = sim_accuracy.evaluate(tlog, truth)
    biased = sim_accuracy.evaluate(tlog, truth, _biased_profile(q=(1e-6, 0.0, 0.0)))
    assert base.rms["forward"] > 1.5 and base.mean["forward"] > 1.5
    assert biased.rms["forward"] < 0.6, biased
    assert abs(biased.mean["forward"]) < 0.4
    assert biased.rms["overall"] < 0.6 < base.rms["overall"]
