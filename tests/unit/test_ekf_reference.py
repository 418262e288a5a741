"""The EKF's algebra against textbook numpy formulations written here (Eq. 3-4, 52
prediction with F = blockdiag(Phi, I) and the Q of Eq. 36; Eq. 53-57 Joseph update
solved by LAPACK), and the prefilter against scipy's lfilter. These are oracles, not
copies of the product: they are written the plain way, the product's kernels the fast
way (``core/ekf_kernels.py``, ``core/ekf_step.py``), and they agree to round-off."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg.lapack import dgesv, dposv
from scipy.signal import butter, lfilter, lfilter_zi

from synthair_companion.core import ekf_step as E
from synthair_companion.core.ekf import AirDataEkf, Noise, rotation_integrals
from synthair_companion.core.frames import dcm_body_to_ned


def ref_predict(x, P, dt, accel, gyro, r_eb, qa, qg, qw, ref_hz, gain=1.0):
    phi, gam = rotation_integrals(gyro, dt)
    x = x.copy()
    x[:3] = phi @ x[:3] + gam @ (np.asarray(accel) + 9.80665 * np.asarray(r_eb)[2])
    u, v, w = x[0], x[1], x[2]
    a1, a2, a3 = qa
    g1, g2, g3 = qg
    sc = dt * ref_hz
    f = np.eye(6)
    f[:3, :3] = phi
    P = f @ P @ f.T
    lv = np.array(((0.0, -w, v), (w, 0.0, -u), (-v, u, 0.0)))  # [v]x
    q = np.zeros((6, 6))
    q[:3, :3] = (np.diag((a1, a2, a3)) + lv @ np.diag((g1, g2, g3)) @ lv.T) * sc
    q[3:, 3:] = np.diag(np.asarray(qw) * (dt * gain))
    return x, P + q


def ref_update(x, P, h, y, r):
    pht = P @ h.T
    s = h @ pht + np.diag(r)
    _, kt, info = dposv(s, pht.T)
    if info != 0:
        _, _, kt, info = dgesv(s, pht.T)
        assert info == 0
    k = kt.T
    a = np.eye(6) - k @ h
    Pn = a @ P @ a.T + k @ np.diag(r) @ kt
    return x + k @ y, 0.5 * (Pn + Pn.T), np.diag(s).copy()


def _close(a, b, rtol):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.maximum(1.0, np.maximum(np.abs(a), np.abs(b)))
    return float(np.max(np.abs(a - b) / scale, initial=0.0)) <= rtol


def _noise(rng) -> Noise:
    return Noise(q_accel=rng.uniform(1e-5, 1e-1, 3), q_gyro=rng.uniform(1e-9, 1e-4, 3),
                 q_wind=rng.uniform(1e-6, 1e-3, 3), r_gnss=rng.uniform(1e-5, 1e-2, 3),
                 r_accel_model=rng.uniform(1e-5, 1e-1, 3), r_sideslip=1.0,
                 reference_rate_hz=25.0)


def test_predict_matches_the_numpy_reference():
    rng = np.random.default_rng(7)
    for _ in range(300):
        noise = _noise(rng)
        ekf = AirDataEkf(noise)
        a = rng.normal(size=(6, 6))
        ekf.P = a @ a.T + 0.1 * np.eye(6)
        ekf.x = rng.normal(0, 10, 6)
        dt = float(rng.choice([1e-4, 0.004, 0.04, 0.1, 0.4]))
        gyro = tuple(rng.normal(0, float(rng.choice([1e-4, 0.3, 3.0])), 3))
        accel = tuple(rng.normal(0, 3, 3) + (0, 0, -9.8))
        r_eb = dcm_body_to_ned(*rng.uniform(-3, 3, 3))
        gain = float(rng.choice([1.0, 100.0]))
        x_ref, p_ref = ref_predict(ekf.x, ekf.P, dt, accel, gyro, r_eb, noise.q_accel,
                                   noise.q_gyro, noise.q_wind, 25.0, gain)
        ekf.predict(dt, accel, gyro, r_eb, gain)
        assert _close(ekf.x, x_ref, 1e-12)
        assert _close(ekf.P, p_ref, 1e-12)


@pytest.mark.parametrize("indefinite", [False, True])
def test_update_matches_the_lapack_reference(indefinite):
    """Cholesky on SPD covariances; the LU fallback when round-off (here: an
    indefinite P) makes S indefinite."""
    rng = np.random.default_rng(11)
    lu_cases = 0
    for _ in range(300):
        m = int(rng.integers(1, 8))
        a = rng.normal(size=(6, 6))
        P = a @ a.T + 1e-3 * np.eye(6)
        if indefinite:
            P = 0.5 * (a + a.T)
        x = rng.normal(0, 10, 6)
        h = rng.normal(size=(m, 6))
        y = rng.normal(0, 2, m)
        r = rng.choice([4e-5, 1e-2, 1.0, 100.0], m)
        s = h @ P @ h.T + np.diag(r)
        if indefinite:
            if np.linalg.eigvalsh(s).min() > 0 or abs(np.linalg.det(s)) < 1e-6:
                continue
            lu_cases += 1
        x_ref, p_ref, s_ref = ref_update(x, P, h, y, r)
        ekf = AirDataEkf(_noise(rng))
        ekf.x, ekf.P = x.copy(), P.copy()
        s_diag = ekf.update(h, y, r)
        scale = max(1.0, float(np.abs(p_ref).max()))
        tol = 1e-12 * (max(1.0, np.linalg.cond(s)) if indefinite else 1.0)
        assert _close(s_diag, s_ref, 1e-12)
        assert _close(ekf.x / scale, x_ref / scale, tol)
        assert _close(ekf.P / scale, p_ref / scale, tol)
    assert not indefinite or lu_cases > 30


def test_a_singular_update_is_reported_not_raised_from_the_kernel():
    ekf = AirDataEkf(_noise(np.random.default_rng(1)))
    ekf.P = np.zeros((6, 6))
    with pytest.raises(np.linalg.LinAlgError):
        ekf.update(np.eye(6)[:2], np.ones(2), np.zeros(2))


def test_prefilter_is_scipys_filter_started_at_steady_state():
    """At two rates: a 5 Hz cutoff at 25 Hz, and capped at 0.4 x 10 Hz = 4 Hz."""
    rng = np.random.default_rng(9)
    consts = np.zeros(E.N_CONSTS)
    consts[E.C_PF_HZ], consts[E.C_PF_FRACTION] = 5.0, 0.4
    for dt, fc in ((0.04, 5.0), (0.1, 4.0)):
        fs = np.zeros(E.FS_SIZE)
        x = rng.normal(0, 5, (200, E.N_CHANNELS))
        inp = np.zeros(E.N_INP)
        got = np.empty_like(x)
        for k, row in enumerate(x):
            inp[E.I_RAW:E.I_RAW + E.N_CHANNELS] = row
            E.prefilter(consts, fs, inp, dt, got[k])
        b, a = butter(2, fc, fs=1.0 / dt)
        for ch in range(E.N_CHANNELS):
            ref, _ = lfilter(b, a, x[:, ch], zi=lfilter_zi(b, a) * x[0, ch])
            np.testing.assert_allclose(got[:, ch], ref, rtol=0, atol=1e-12)


def test_without_a_cutoff_the_prefilter_passes_through():
    consts = np.zeros(E.N_CONSTS)
    consts[E.C_PF_HZ] = -1.0
    fs, inp, out = np.zeros(E.FS_SIZE), np.zeros(E.N_INP), np.empty(E.N_CHANNELS)
    inp[E.I_RAW:E.I_RAW + E.N_CHANNELS] = np.arange(9.0)
    E.prefilter(consts, fs, inp, 0.04, out)
    assert out.tolist() == list(range(9))
