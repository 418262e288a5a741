"""The optimised per-step hot path gives the numbers of the straightforward one.

The filter step runs compiled kernels (numba, ``core/ekf_kernels.py``,
``models/force_kernel.py``) and scalar Python instead of numpy calls. These tests
keep a plain numpy reference of the EKF algebra here (the formulation the kernels
replaced: Eq. 3-4, 52 prediction, Eq. 53-57 Joseph-form update) and require the
optimised path to match it to floating-point reassociation (1e-12 on one step,
1e-9 over a whole shared-log segment), with the numba-free fallback too.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SITL_PLANE as PLANE
from conftest import SITL_QUADPLANE as QUAD
from scipy.linalg.lapack import dgesv, dposv

from synthair_companion.core import ekf_kernels as K
from synthair_companion.core.butterworth import AdaptiveButter2
from synthair_companion.core.ekf import AirDataEkf, Noise, rotation_integrals
from synthair_companion.core.frames import dcm_body_to_ned
from synthair_companion.core.pipeline import Pipeline
from synthair_companion.models import ModelInputs, build_force_model
from synthair_companion.models.force_kernel import pack_params, specific_force_kernel
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile


# ----------------------------------------------------------------- plain references
def ref_predict(x, P, dt, accel, gyro, r_eb, qa, qg, qw, ref_hz, gain=1.0, floor=None):
    """The numpy prediction the kernel replaced (F = blockdiag(Phi, I), Q of Eq. 36)."""
    phi, gam = rotation_integrals(gyro, dt)
    x = x.copy()
    x[:3] = phi @ x[:3] + gam @ (np.asarray(accel) + 9.80665 * np.asarray(r_eb)[2])
    u, v, w = x[0], x[1], x[2]
    a1, a2, a3 = qa
    if floor is not None:
        a1, a2, a3 = max(a1, floor[0]), max(a2, floor[1]), max(a3, floor[2])
    g1, g2, g3 = qg
    sc = dt * ref_hz
    f = np.eye(6)
    f[:3, :3] = phi
    P = f @ P @ f.T
    q = np.zeros((6, 6))
    q[0, 0] = (a1 + g2 * w * w + g3 * v * v) * sc
    q[1, 1] = (a2 + g1 * w * w + g3 * u * u) * sc
    q[2, 2] = (a3 + g1 * v * v + g2 * u * u) * sc
    q[0, 1] = q[1, 0] = -g3 * u * v * sc
    q[0, 2] = q[2, 0] = -g2 * u * w * sc
    q[1, 2] = q[2, 1] = -g1 * v * w * sc
    q[3:, 3:] = np.diag(np.asarray(qw) * (dt * gain))
    return x, P + q


def ref_update(x, P, h, y, r):
    """Joseph-form update with K^T = S^-1 (P H^T)^T by LAPACK (dposv, else dgesv)."""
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


class ReferenceEkf(AirDataEkf):
    """AirDataEkf with every hot-path entry done by the plain references above."""

    __slots__ = ()

    def predict(self, dt, accel, gyro, r_eb, wind_q_gain=1.0):
        n = self.noise
        self.x, self.P = ref_predict(self.x, self.P, dt, accel, gyro, r_eb, n.q_accel,
                                     n.q_gyro, n.q_wind, n.reference_rate_hz, wind_q_gain,
                                     self.accel_var_floor)

    def update(self, h_rows, innov, r_diag):
        self.x, self.P, s = ref_update(self.x, self.P, h_rows, innov, r_diag)
        return s

    def update_packed(self, hyr):
        return self.update(hyr[:, :6], hyr[:, 6], hyr[:, 7])

    def innovation_variance(self, h_rows, r_diag):
        return np.array([h @ self.P @ h for h in h_rows]) + r_diag

    def outputs(self):
        v = self.x[:3]
        va = float(np.linalg.norm(v))
        if va < 1e-3:
            sig = math.sqrt(max(np.trace(self.P[:3, :3]) / 3.0, 0.0))
        else:
            g = v / va
            sig = math.sqrt(max(g @ self.P[:3, :3] @ g, 0.0))
        fin = 1.0 if np.isfinite(self.x).all() and np.isfinite(self.P).all() else 0.0
        return [va, sig, fin, *self.x.tolist(), *np.diag(self.P)[3:].tolist()]


def _close(a, b, rtol):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.maximum(1.0, np.maximum(np.abs(a), np.abs(b)))
    return float(np.max(np.abs(a - b) / scale, initial=0.0)) <= rtol


def _noise(rng) -> Noise:
    return Noise(q_accel=rng.uniform(1e-5, 1e-1, 3), q_gyro=rng.uniform(1e-9, 1e-4, 3),
                 q_wind=rng.uniform(1e-6, 1e-3, 3), r_gnss=rng.uniform(1e-5, 1e-2, 3),
                 r_accel_model=rng.uniform(1e-5, 1e-1, 3), r_sideslip=1.0,
                 reference_rate_hz=25.0)


# ------------------------------------------------------------------ one step, random
def test_predict_matches_numpy_reference():
    rng = np.random.default_rng(7)
    for _ in range(500):
        noise = _noise(rng)
        ekf = AirDataEkf(noise)
        a = rng.normal(size=(6, 6))
        ekf.P = a @ a.T + 0.1 * np.eye(6)
        ekf.x = rng.normal(0, 10, 6)
        dt = float(rng.choice([1e-4, 0.004, 0.04, 0.1, 0.4]))
        gyro = tuple(rng.normal(0, float(rng.choice([1e-4, 0.3, 3.0])), 3))
        accel = tuple(rng.normal(0, 3, 3) + (0, 0, -9.8))
        r_eb = dcm_body_to_ned(*rng.uniform(-3, 3, 3))
        floor = tuple(rng.uniform(0, 0.2, 3)) if rng.random() < 0.5 else None
        ekf.accel_var_floor = floor
        gain = float(rng.choice([1.0, 100.0]))
        x_ref, p_ref = ref_predict(ekf.x, ekf.P, dt, accel, gyro, r_eb, noise.q_accel,
                                   noise.q_gyro, noise.q_wind, 25.0, gain, floor)
        ekf.predict(dt, accel, gyro, r_eb, gain)
        assert _close(ekf.x, x_ref, 1e-12)
        assert _close(ekf.P, p_ref, 1e-12)


@pytest.mark.parametrize("indefinite", [False, True])
def test_update_matches_numpy_reference(indefinite):
    """Cholesky path on SPD covariances; the LU fallback when round-off (here: an
    indefinite P) makes S indefinite."""
    rng = np.random.default_rng(11)
    lu_cases = 0
    for _ in range(500):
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
        cond = np.linalg.cond(s) if indefinite else 1.0
        tol = 1e-12 * max(1.0, cond)
        assert _close(s_diag, s_ref, 1e-12)
        assert _close(ekf.x / scale, x_ref / scale, tol)
        assert _close(ekf.P / scale, p_ref / scale, tol)
        ekf.x, ekf.P = x.copy(), P.copy()
        s2 = ekf.update_packed(np.column_stack((h, y, r)))
        assert _close(s2, s_ref, 1e-12) and _close(ekf.x / scale, x_ref / scale, tol)
    assert not indefinite or lu_cases > 50


def test_fallback_functions_match_kernels():
    """The numpy functions that run without numba against the compiled kernels."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        a = rng.normal(size=(6, 6))
        P = a @ a.T + np.eye(6)
        x = rng.normal(0, 10, 6)
        prm = np.concatenate(([0.04], rng.normal(0, 3, 3), rng.normal(0, 1, 3),
                              rng.uniform(-1, 1, 3), rng.uniform(1e-5, 1e-1, 10)))
        x1, p1, x2, p2 = x.copy(), P.copy(), x.copy(), P.copy()
        K._predict_py(x1, p1, prm)
        K.predict_kernel(x2, p2, prm)
        assert _close(x1, x2, 1e-12) and _close(p1, p2, 1e-12)
        m = int(rng.integers(1, 8))
        h, y, r = rng.normal(size=(m, 6)), rng.normal(size=m), rng.uniform(1e-4, 1, m)
        s1, s2 = np.empty(m), np.empty(m)
        assert K._update_py(x1, p1, h, y, r, s1) == K.update_kernel(x2, p2, h, y, r, s2) == 0
        assert _close(x1, x2, 1e-11) and _close(p1, p2, 1e-11) and _close(s1, s2, 1e-12)
        q1, q2 = np.empty(m), np.empty(m)
        K._quad_forms_py(p1, h, q1)
        K.quad_forms(p1, h, q2)
        assert _close(q1, q2, 1e-12)
        o1, o2 = np.empty(12), np.empty(12)
        K._outputs_py(x1, p1, o1)
        K.outputs_kernel(x1, p1, o2)
        assert _close(o1, o2, 1e-12)
    bad = np.eye(6)
    bad[2, 3] = np.nan
    assert not K.all_finite(np.zeros(6), bad) and not K._all_finite_py(np.zeros(6), bad)


@pytest.mark.parametrize("profile", ["vsqp", "quadplane", "fixedwing"])
def test_force_model_paths_match(profile):
    prof = load_profile(profile)
    model = build_force_model(prof.model, prof.vehicle.mass_kg)
    prm, out = pack_params(model), np.empty(12)
    rng = np.random.default_rng(5)
    for _ in range(3000):
        vel = tuple(float(c) for c in rng.normal(0, 15, 3) * rng.choice([0.02, 1.0]))
        rp, rh = (float(c) for c in rng.uniform(0, 9000, 2))
        sk = float(rng.uniform(-0.3, 1.9))
        f_ref, j_ref = model.specific_force(vel, ModelInputs(rp, rh, sk))
        f_py, j_py = model.specific_force_values(*vel, rp, rh, sk)
        assert _close(f_py, f_ref, 0.0) and _close(j_py, j_ref, 0.0)  # same operations
        if specific_force_kernel is not None:
            specific_force_kernel(prm, *vel, rp, rh, sk, out)
            assert _close(out[:3], f_ref, 1e-14) and _close(out[3:], j_ref.ravel(), 1e-14)


def test_prefilter_is_scipys_filter_started_at_steady_state():
    """The prefilter against an independent implementation: scipy's lfilter with the
    steady-state initial condition of the first sample (lfilter_zi), at two rates (a
    5 Hz cutoff at 25 Hz; capped at 0.4 x 10 Hz = 4 Hz)."""
    from scipy.signal import butter, lfilter, lfilter_zi

    rng = np.random.default_rng(9)
    for dt, fc in ((0.04, 5.0), (0.1, 4.0)):
        f = AdaptiveButter2(9, 5.0)
        x = rng.normal(0, 5, (200, 9))
        got = np.array([f.filter_values(row.tolist(), dt) for row in x])
        b, a = butter(2, fc, fs=1.0 / dt)
        for ch in range(9):
            ref, _ = lfilter(b, a, x[:, ch], zi=lfilter_zi(b, a) * x[0, ch])
            np.testing.assert_allclose(got[:, ch], ref, rtol=0, atol=1e-12)


# ------------------------------------------------------------- shared-log segments
def _dump(results) -> list[list[float]]:
    rows = []
    for r in results:
        inn = [v for k in sorted(r.innovations) for v in r.innovations[k]]
        rows.append([r.t_s, r.airspeed_mps, r.airspeed_sigma_mps, *r.wind_ned_mps,
                     *r.wind_var, *r.vel_body_mps, r.alpha_deg, r.beta_deg, *inn])
    return rows


def _run(log, profile, estimator, reference, end_s):
    prof = load_profile(profile)
    pipe = Pipeline(prof, estimator)
    if reference:
        pipe.ekf = ReferenceEkf(pipe.noise)
        pipe._fm_params = None  # ForceModel.specific_force_values (pure Python)
    run = process_tlog(log, prof, estimator, end_s=end_s, pipeline=pipe)
    names = [tuple(sorted(r.innovations)) for r in run.results]
    return _dump(run.results), names, pipe.counters


@pytest.mark.parametrize("log,profile,estimator", [
    (PLANE, "kinematic", None),
    (QUAD, "quadplane", "force-model"),
])
def test_pipeline_on_shared_log_matches_reference(log, profile, estimator):
    if not log.exists():
        pytest.fail(f"{log} not available (tests/data/README.md)")
    fast, names_f, c_f = _run(log, profile, estimator, False, 150.0)
    ref, names_r, c_r = _run(log, profile, estimator, True, 150.0)
    assert len(fast) > 1000 and names_f == names_r
    assert c_f == c_r  # gating, resets and missing-input counts alike
    # Summation-order differences (1e-16 a step) grow through 150 s of filter
    # recursion: up to 1.2e-9 relative measured on the quadplane log; a wrong term in
    # either formulation shows at 1e-4 or more.
    for a, b in zip(fast, ref, strict=True):
        assert _close(a, b, 1e-8), (a, b)


def test_numba_free_fallback_gives_the_same_numbers():
    """Without numba (import blocked) the pipeline takes the numpy/Python path."""
    if not QUAD.exists():
        pytest.fail("shared log not available (tests/data/README.md)")
    code = (
        "import sys, json; sys.modules['numba'] = None\n"
        "from synthair_companion.core import ekf_kernels as K\n"
        "from synthair_companion.models import force_kernel as F\n"
        "assert not K.HAVE_NUMBA and F.specific_force_kernel is None\n"
        "from synthair_companion.offline import process_tlog\n"
        "from synthair_companion.settings.profile import load_profile\n"
        "sys.path[:0] = sys.argv[2:4]  # the module and tests/ (its conftest)\n"
        "from test_hot_path_equivalence import _dump\n"
        "p = load_profile('quadplane')\n"
        "run = process_tlog(sys.argv[1], p, 'force-model', end_s=60.0)\n"
        "print(json.dumps(_dump(run.results)))\n"
    )
    here = Path(__file__).parent
    out = subprocess.run([sys.executable, "-c", code, str(QUAD), str(here), str(here.parent)],
                         capture_output=True, text=True, check=True, timeout=300)
    slow = json.loads(out.stdout)
    prof = load_profile("quadplane")
    fast = _dump(process_tlog(QUAD, prof, "force-model", end_s=60.0).results)
    assert len(fast) == len(slow) > 500
    for a, b in zip(fast, slow, strict=True):
        assert _close(a, b, 1e-9)
