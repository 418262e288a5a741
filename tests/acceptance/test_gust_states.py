"""The gust states (``NoiseSection.gust_sigma_mps``, core/ekf.py).

State x = [u, v, w, mu_n, mu_e, mu_d, b_i ..., g_n, g_e]; the wind is mu + (g_n, g_e, 0)
with g a first-order Gauss-Markov process (Dryden, Wenz & Johansen Eq. 11-15):
g <- phi_g g + n, phi_g = exp(-V dt / L_g), E[n n^T] = sigma_g^2 (1 - phi_g^2) I, and
the air velocity takes the opposite change, v <- ... + (1 - phi_g) C g - C n with
C = R_Eb^T [e_n e_e], so that the ground velocity R_Eb v + mu + E g is what the
accelerometer integrated. Checked here: the prediction and GNSS Jacobians against
finite differences, that gust noise leaves the ground velocity untouched, the
stationary variance, the kernels against plain numpy, SPD covariance, the compiled
step against the plain one to the last bit, and what the states are for: in
moderate turbulence the 6-state filter's GNSS innovations carry the gusts, the gust
model's do not.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import assert_stays_spd, fd_jacobian

from synthair_companion.core import ekf_kernels as K
from synthair_companion.core import ekf_step as E
from synthair_companion.core.ekf import AirDataEkf, Noise, rotation_integrals
from synthair_companion.core.frames import dcm_body_to_ned
from synthair_companion.core.pipeline import Pipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import Profile, load_profile
from synthair_companion.sim import SimConfig, simulate_to_files

RNG = np.random.default_rng(31)
SIGMA, LENGTH = 2.2, 200.0


def _profile(name: str = "vsqp", gust: float | None = SIGMA, q_bias=None) -> Profile:
    d = load_profile(name).model_dump()
    d["noise"]["gust_sigma_mps"] = gust
    d["noise"]["q_model_bias"] = q_bias
    return Profile.model_validate(d)


def _noise(q_bias=(1e-4, 2e-4, 3e-4), sigma=SIGMA) -> Noise:
    n = load_profile("vsqp").noise
    return Noise(np.array(n.q_accel), np.array(n.q_gyro), np.array(n.q_wind),
                 np.array(n.r_gnss), np.array(n.r_accel_model), None, 25.0,
                 np.array(q_bias), sigma, LENGTH, 1.0)


# ------------------------------------------------------------------ configuration
def test_gust_states_are_the_force_model_filters_only():
    p = Pipeline(_profile())
    assert p.gust_axes == (0, 1) and p.ekf.n == 8
    assert p.ekf.gust_state(0) == 6 and p.ekf.gust_state(1) == 7 and p.ekf.gust_state(2) == -1
    # after the model-bias states
    p = Pipeline(_profile(q_bias=[1e-6, 0.0, 1e-6]))
    assert p.ekf.n == 10 and p.ekf.bias_state(2) == 7 and p.ekf.gust_state(0) == 8
    # no model, nothing that sees a gust: the kinematic estimator keeps 6 states
    assert Pipeline(_profile(), "kinematic").ekf.n == 6
    assert Pipeline(_profile(gust=None)).ekf.n == 6
    for name in ("quadplane", "fixedwing", "kinematic"):
        assert Pipeline(load_profile(name)).ekf.n == 6
    with pytest.raises(ValueError):
        AirDataEkf(_noise(), (), (0,))
    with pytest.raises(ValueError):
        AirDataEkf(_noise(sigma=0.0), (), (0, 1))


def test_initial_gust_variance_is_the_stationary_one():
    ekf = AirDataEkf(_noise(), (0,), (0, 1))
    ekf.initialise(np.zeros(3), 1.0, np.array((25.0, 25.0, 1.0)), 0.25)
    np.testing.assert_array_equal(np.diag(ekf.P), (1, 1, 1, 25, 25, 1, 0.25, SIGMA**2,
                                                   SIGMA**2))


# ------------------------------------------------------------------ Jacobians
def _without_noise(f: AirDataEkf) -> AirDataEkf:
    """Every Q but the gusts' zeroed (the constants of the filter's step)."""
    for at in (E.C_QA, E.C_QG, E.C_QW, E.C_QB):
        f.consts[at:at + 3] = 0.0
    return f


def _ekf_without_noise(bias_axes=(0, 2)):
    return _without_noise(AirDataEkf(_noise(), bias_axes, (0, 1)))


@pytest.mark.parametrize("speed", [20.0, 0.5])  # above V_min, and floored
def test_prediction_jacobian_matches_finite_differences(speed):
    """F of the gust model (core/ekf.py), the d phi_g / dv terms included: P = 0
    through a step with every Q zeroed except the gusts' gives Q only, and with P = I
    and no Q, F F^T."""
    ekf = _ekf_without_noise()
    n = ekf.n
    r_eb = dcm_body_to_ned(0.3, -0.1, 2.0)
    accel, gyro, dt = np.array((0.4, -0.2, -9.5)), (0.5, -0.3, 0.8), 0.04

    def step(x):
        ekf.x = np.array(x, float)
        ekf.P = np.zeros((n, n))
        ekf.predict(dt, accel, gyro, r_eb)
        return ekf.x.copy()

    for _ in range(10):
        v = RNG.normal(0, 1, 3)
        x0 = np.concatenate((speed * v / np.linalg.norm(v), RNG.normal(0, 4, 3),
                             RNG.normal(0, 0.3, 2), RNG.normal(0, 2, 2)))
        j = fd_jacobian(step, x0)
        var = ekf.consts[E.C_GUST + 2]
        ekf.consts[E.C_GUST + 2] = 0.0  # sigma_g = 0: no Q at all
        ekf.x, ekf.P = x0.copy(), np.eye(n)
        ekf.predict(dt, accel, gyro, r_eb)
        ekf.consts[E.C_GUST + 2] = var
        np.testing.assert_allclose(ekf.P, j @ j.T, atol=1e-8)
        phi, _ = rotation_integrals(gyro, dt)
        if speed < 1.0:  # floored: no d phi_g / dv, F's velocity block is Phi
            np.testing.assert_allclose(j[:3, :3], phi, atol=1e-8)
            np.testing.assert_allclose(j[8:, :3], 0.0, atol=1e-10)
        phig = math.exp(-max(speed, 1.0) * dt / LENGTH)
        np.testing.assert_allclose(j[8:, 8:], phig * np.eye(2), atol=1e-8)
        np.testing.assert_allclose(j[:3, 8:], (1 - phig) * r_eb.T[:, :2], atol=1e-8)
        np.testing.assert_allclose(j[3:8, :], np.eye(n)[3:8], atol=1e-10)


def test_gust_noise_leaves_the_ground_velocity_alone():
    """The predicted ground velocity R_Eb v + mu + E g and its covariance do not depend
    on the gust model: gust decay and gust noise only move the air/wind split."""
    ekf = _ekf_without_noise(())
    six = _without_noise(AirDataEkf(_noise(), (), ()))
    for _ in range(50):
        r_eb = dcm_body_to_ned(*RNG.uniform((-1.0, -0.5, -math.pi), (1.0, 0.5, math.pi)))
        x0 = np.concatenate((RNG.normal(0, 10, 3), RNG.normal(0, 4, 3), RNG.normal(0, 2, 2)))
        accel, gyro = RNG.normal(0, 2, 3) + (0, 0, -9.8), tuple(RNG.normal(0, 0.5, 3))
        h = np.hstack((r_eb, np.eye(3), np.eye(3)[:, :2]))
        ekf.x, ekf.P = x0.copy(), np.zeros((8, 8))
        ekf.predict(0.04, accel, gyro, r_eb)
        six.x = np.concatenate((x0[:3], x0[3:6] + (x0[6], x0[7], 0.0)))
        six.P = np.zeros((6, 6))
        six.predict(0.04, accel, gyro, r_eb)
        # the step's attitude is that of the end of the step in both
        np.testing.assert_allclose(h @ ekf.x, r_eb @ six.x[:3] + six.x[3:6], atol=1e-9)
        assert np.abs(h @ ekf.P @ h.T).max() < 1e-14
        assert ekf.P[6, 6] > 0.0 and ekf.P[7, 7] > 0.0


def test_gust_variance_is_stationary_without_measurements():
    ekf = AirDataEkf(_noise(), (), (0, 1))
    ekf.initialise(np.array((18.0, 0.0, 1.0)), 1.0, np.array((1.0, 1.0, 1.0)))
    ekf.x[6:] = 0.0
    r_eb = dcm_body_to_ned(0.0, 0.05, 1.0)
    for _ in range(2000):  # 80 s, eight correlation times at 18 m/s
        ekf.predict(0.04, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0), r_eb)
    np.testing.assert_allclose(np.diag(ekf.P)[6:], SIGMA**2, rtol=1e-6)


def test_gnss_jacobian_has_the_gust_terms():
    """The GNSS rows the step fuses (``ekf_step.gnss_rows``) against finite
    differences of h = R_Eb v + mu + E g."""
    f = AirDataEkf(_noise(), (0,), (0, 1))
    r_eb = dcm_body_to_ned(-0.2, 0.1, -1.0)
    inp = np.zeros(E.N_INP)
    inp[E.I_R:E.I_R + 9] = np.asarray(r_eb).ravel()
    inp[E.I_VEL:E.I_VEL + 3] = (15.0, -3.0, 1.0)
    gh, gy, gr = np.zeros((3, 9)), np.empty(3), np.empty(3)
    gc = np.empty(3, dtype=np.int64)

    def h(x):
        E.gnss_rows(np.asarray(x, float), f.P, f.consts, inp, 0.0, 0.0, 0.0, gh, gy, gr, gc)
        return np.array((15.0, -3.0, 1.0)) - gy

    x0 = np.array((18.0, -1.0, 1.5, 2.0, 1.0, 0.0, 0.4, 1.2, -0.8))
    fd = fd_jacobian(h, x0)
    np.testing.assert_allclose(h(x0), r_eb @ x0[:3] + x0[3:6] + (1.2, -0.8, 0.0), atol=1e-12)
    np.testing.assert_allclose(gh, fd, atol=1e-8)
    np.testing.assert_array_equal(gh[:, 7:], ((1, 0), (0, 1), (0, 0)))


# ------------------------------------------------------------------ kernels, numerics
def _ref_predict(x, P, prm):
    """The gust model's prediction the plain numpy way (core/ekf.py): F with the
    d phi_g / dv terms at the prior |v|, Q of Eq. 36 plus the random walks and the gust
    noise n on g and -C n on v."""
    n = len(x)
    dt = prm[0]
    phi, gam = rotation_integrals(tuple(prm[4:7]), dt)
    o = K.GUST_AT
    c = prm[o + 4:o + 10].reshape(2, 3).T  # C = R_Eb^T [e_n e_e]
    inv_l, var, vmin = prm[o + 1], prm[o + 2], prm[o + 3]
    sp = float(np.linalg.norm(x[:3]))
    phig = math.exp(-max(sp, vmin) * dt * inv_l)
    dphi = -phig * dt * inv_l * x[:3] / sp if sp >= vmin else np.zeros(3)
    g = x[n - 2:]
    f = np.eye(n)
    f[:3, :3] = phi - np.outer(c @ g, dphi)
    f[:3, n - 2:] = (1.0 - phig) * c
    f[n - 2:, :3] = np.outer(g, dphi)
    f[n - 2:, n - 2:] = phig * np.eye(2)
    xn = x.copy()
    xn[:3] = phi @ x[:3] + (1.0 - phig) * c @ g + gam @ (prm[1:4] + K.GRAVITY_MPS2 * prm[7:10])
    xn[n - 2:] = phig * g
    u, v, w = xn[:3]
    lv = np.array(((0.0, -w, v), (w, 0.0, -u), (-v, u, 0.0)))
    q = np.zeros((n, n))
    q[:3, :3] = (np.diag(prm[10:13]) + lv @ np.diag(prm[13:16]) @ lv.T) * prm[16]
    q[3:6, 3:6] = np.diag(prm[17:20])
    q[6:n - 2, 6:n - 2] = np.diag(prm[20:20 + n - 8])
    qg = var * (1.0 - phig**2)
    q[:3, :3] += qg * c @ c.T
    q[:3, n - 2:] -= qg * c
    q[n - 2:, :3] -= qg * c.T
    q[n - 2:, n - 2:] += qg * np.eye(2)
    return xn, f @ P @ f.T + q


def _prm(rng, n_gust=2.0):
    r_eb = dcm_body_to_ned(*rng.uniform(-1, 1, 3))
    return np.concatenate(([0.04], rng.normal(0, 3, 3), rng.normal(0, 1, 3), r_eb[2],
                           rng.uniform(1e-5, 1e-1, 13),
                           [n_gust, 1.0 / LENGTH, SIGMA**2, 1.0], r_eb[0], r_eb[1]))


@pytest.mark.parametrize("n", [8, 9, 11])
def test_predict_kernel_matches_numpy(n):
    assert len(_prm(RNG)) == K.PREDICT_PARAMS
    for _ in range(200):
        a = RNG.normal(size=(n, n))
        P = a @ a.T + 0.1 * np.eye(n)
        x = RNG.normal(0, 5, n)
        prm = _prm(RNG)
        x1, p1 = _ref_predict(x, P, prm)
        x2, p2 = x.copy(), P.copy()
        K.predict_kernel(x2, p2, prm)
        np.testing.assert_allclose(p2, p1, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(x2, x1, rtol=1e-12, atol=1e-12)
        assert np.array_equal(p2, p2.T)


def test_a_gust_count_of_zero_is_the_filter_without_gusts():
    """The 6-state and model-bias layouts, with or without the gust entries, give the
    same numbers (the gust entries are read only when n_g is 2)."""
    for n in (6, 7, 9):
        for _ in range(50):
            a = RNG.normal(size=(n, n))
            P = a @ a.T + 0.1 * np.eye(n)
            x = RNG.normal(0, 5, n)
            prm = _prm(RNG, 0.0)
            x1, p1, x2, p2 = x.copy(), P.copy(), x.copy(), P.copy()
            K.predict_kernel(x1, p1, prm)
            K.predict_kernel(x2, p2, prm[:K.GUST_AT].copy())
            assert np.array_equal(x1, x2) and np.array_equal(p1, p2)


def test_covariance_with_gust_states_stays_symmetric_positive_definite():
    rng = np.random.default_rng(5)
    ekf = AirDataEkf(_noise(), (0,), (0, 1))
    ekf.initialise(np.array((15.0, 0.0, 1.0)), 1.0, np.array((25.0, 25.0, 1.0)), 0.25)
    assert_stays_spd(ekf, rng, 20_000, max_airspeed_mps=100.0)


def test_gusts_stay_out_of_the_gnss_innovations(tmp_path):
    """The estimator's own model as the truth (no coefficient error, no unmodelled
    effects) in moderate Dryden turbulence: the 6-state filter's horizontal GNSS
    innovations carry the gusts (0.87 m/s standard deviation with the profile's
    vertical wind, 1.4-2.3 with the calm one, against a GNSS good to 5 cm/s), the gust
    model's stay near the calm-air 0.1 m/s, and the forward-flight airspeed is closer
    to the truth."""
    from conftest import load_tool

    sa = load_tool("sim_accuracy")
    tlog, truth = tmp_path / "m.tlog", tmp_path / "m.csv"
    simulate_to_files(SimConfig("vsqp-transition", seed=2, perturbation=0.0,
                                unmodelled_effects=False), tlog, truth)
    tr = sa.read_truth(truth)
    stats = {}
    for label, gust in (("six", None), ("gust", SIGMA)):
        prof = _profile(gust=gust)
        run = process_tlog(tlog, prof, "force-model")
        rx = np.array([r.rx_s for r in run.results])
        fw = tr["phase"][np.clip(np.searchsorted(tr["t_s"], rx), 0, len(tr["t_s"]) - 1)]
        fw = fw == "forward"
        sd = [np.nanstd(np.array([r.innovations.get(nm, (np.nan, 0.0))[0]
                                  for r in run.results])[fw]) for nm in ("gnss_n", "gnss_e")]
        # the same run scored against the truth (evaluate would process the log again)
        stats[label] = (max(sd), sa.evaluate(tlog, truth, prof, run=run).rms["forward"])
    assert stats["six"][0] > 0.5, stats
    assert stats["gust"][0] < 0.2, stats
    assert stats["six"][0] > 5.0 * stats["gust"][0], stats
    assert stats["gust"][1] < 0.8 * stats["six"][1], stats
