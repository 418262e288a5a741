"""The EKF's per-step algebra: one implementation, compiled by numba where it can run.

* :func:`predict` -- Eq. 3-4 and Eq. 52: Phi = exp(-[omega]x dt) and Gamma by
  Rodrigues' formula (:func:`rodrigues_coefficients`), v <- Phi v + Gamma b,
  P <- F P F^T + Q with F = blockdiag(Phi, I) exploited (the wind block, and the
  model-bias block of a filter that has one, are unchanged by F),
  Q_v = Q_a + [v]x Q_g [v]x^T (Eq. 36, 48), Q_mu = q_wind dt and Q_b = q_b dt. A filter
  with (horizontal) gust states g has the F and Q of ``ekf``'s gust model instead:
  v <- Phi v + Gamma b + (1 - phi_g) C g, g <- phi_g g, C = R_Eb^T [e_n e_e], with
  the gust's driving noise entering v as -C n (the ground velocity does not see it).
* :func:`update` -- Eq. 53-57, Joseph form: S = H P H^T + R, K = P H^T S^-1
  (Cholesky; Gaussian elimination with partial pivoting if round-off made S
  indefinite), x <- x + K y, P <- (I - KH) P (I - KH)^T + K R K^T, symmetrised.
* :func:`update_packed` -- the same with [H | y | r] packed in one m x (n + 2) array.
* :func:`outputs` -- airspeed |v| and its sigma, finiteness, x, wind variances.
* :func:`quad_forms` -- diag(H P H^T) (innovation variances of rows not fused).

Every function takes the state dimension from x (6, or 6 plus the model-bias and gust
states of ``ekf.AirDataEkf``). They are plain Python on floats and numpy arrays:
``jit_together`` compiles them as one unit where numba runs (``*_kernel`` below), and
where it cannot they run as they are, with the same numbers
(tests/acceptance/test_compiled_paths.py runs one log both ways). tests/unit/
test_jacobians.py checks the prediction against expm, an ODE solution and finite
differences, and the measurement rows against finite differences.
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.compiled import HELPERS, jit_together

GRAVITY_MPS2 = 9.80665

#: Layout of the predict parameter vector (one array so the call checks one argument).
#: dt, accel (3), gyro (3), third row of R_Eb (3), accel variance (3, floor applied),
#: gyro variance (3), the dt * reference-rate scale, wind variance * dt * gain (3),
#: then the model-bias random-walk variance q_b * dt of each bias state (x[6:], at most
#: ``MAX_BIAS_STATES``; read only for a filter that has them), then the gust states'
#: count n_g (0, or 2: the last two entries of x are g_n, g_e), 1 / L_g [1/m],
#: sigma_g^2 [(m/s)^2], the least speed V_min [m/s] of
#: phi_g = exp(-max(|v|, V_min) dt / L_g), and the first two rows of R_Eb (the
#: columns of C = R_Eb^T [e_n e_e]). A vector that ends before GUST_AT (the 6-state
#: and model-bias layouts) has no gust states.
MAX_BIAS_STATES = 3
GUST_AT = 20 + MAX_BIAS_STATES
PREDICT_PARAMS = GUST_AT + 10


def rodrigues_coefficients(wx: float, wy: float, wz: float, dt: float
                           ) -> tuple[float, float, float, float]:
    """a, b, c and |w|^2 of ``ekf.rotation_integrals`` (Taylor series for small angles):
    a = sin(th)/|w|, b = (1 - cos th)/|w|^2, c = (dt - sin(th)/|w|)/|w|^2, th = |w| dt.
    """
    wn2 = wx * wx + wy * wy + wz * wz
    th2 = wn2 * dt * dt
    if th2 < 1e-6:
        a = dt * (1.0 - th2 / 6.0)
        b = dt * dt * (0.5 - th2 / 24.0)
        c = dt**3 * (1.0 / 6.0 - th2 / 120.0)
    else:
        wn = math.sqrt(wn2)
        sn = math.sin(wn * dt)
        a = sn / wn
        b = (1.0 - math.cos(wn * dt)) / wn2
        c = (dt - sn / wn) / wn2
    return a, b, c, wn2


def add_process_noise(P: np.ndarray, x: np.ndarray, prm: np.ndarray, phig: float) -> None:
    """P += Q (Eq. 36, 48): Q_v = Q_a + [v]x Q_g [v]x^T for diagonal Q_g, times the dt
    scale, plus the wind and model-bias random walks and, with gust states decaying by
    ``phig`` this step, their driving noise. Shared by the numpy and the compiled
    predict."""
    u, v, w = x[0], x[1], x[2]
    a1, a2, a3, g1, g2, g3, sc = prm[10], prm[11], prm[12], prm[13], prm[14], prm[15], prm[16]
    P[0, 0] += (a1 + g2 * w * w + g3 * v * v) * sc
    P[1, 1] += (a2 + g1 * w * w + g3 * u * u) * sc
    P[2, 2] += (a3 + g1 * v * v + g2 * u * u) * sc
    q01 = -g3 * u * v * sc
    q02 = -g2 * u * w * sc
    q12 = -g1 * v * w * sc
    P[0, 1] += q01
    P[1, 0] += q01
    P[0, 2] += q02
    P[2, 0] += q02
    P[1, 2] += q12
    P[2, 1] += q12
    P[3, 3] += prm[17]
    P[4, 4] += prm[18]
    P[5, 5] += prm[19]
    n = x.shape[0]
    ng = int(prm[GUST_AT]) if prm.shape[0] > GUST_AT else 0
    for i in range(6, n - ng):  # model-bias random walk, E[(b_k+1 - b_k)^2] = q_b dt
        P[i, i] += prm[14 + i]
    if ng:
        # Gauss-Markov gusts, driving noise n of variance q_g = sigma_g^2 (1 - phi_g^2)
        # (stationary variance sigma_g^2) on g and -C n on v: Q_gg = q_g I,
        # Q_vg = -q_g C, Q_vv += q_g C C^T
        qg = prm[GUST_AT + 2] * (1.0 - phig * phig)
        o = GUST_AT + 4
        for i in range(3):
            ci0, ci1 = prm[o + i], prm[o + 3 + i]
            for j in range(3):
                P[i, j] += qg * (ci0 * prm[o + j] + ci1 * prm[o + 3 + j])
            P[i, n - 2] -= qg * ci0
            P[n - 2, i] -= qg * ci0
            P[i, n - 1] -= qg * ci1
            P[n - 1, i] -= qg * ci1
        P[n - 2, n - 2] += qg
        P[n - 1, n - 1] += qg


def gust_decay(u: float, v: float, w: float, prm: np.ndarray) -> tuple[float, float]:
    """phi_g = exp(-V dt / L_g), V = max(|v|, V_min): the one-step decay of a
    first-order Gauss-Markov gust whose correlation time is the time L_g / V the
    vehicle takes to fly through a gust of length scale L_g (Dryden, frozen
    turbulence; Wenz & Johansen Eq. 11-13), and s with d phi_g / d v = s v
    (s = -phi_g dt / (L_g |v|), 0 where V is floored). 1/L_g = 0 gives (1, 0)."""
    sp = math.sqrt(u * u + v * v + w * w)
    if sp < prm[GUST_AT + 3]:
        return math.exp(-prm[GUST_AT + 3] * prm[0] * prm[GUST_AT + 1]), 0.0
    phig = math.exp(-sp * prm[0] * prm[GUST_AT + 1])
    return phig, -phig * prm[0] * prm[GUST_AT + 1] / sp


def ikk2(out, d, a, b, wx, wy, wz, wn2):
    """out = d I - a K + b K^2 for K = [w]x; K^2 = w w^T - |w|^2 I (Rodrigues)."""
    e = d - b * wn2
    out[0, 0] = e + b * wx * wx
    out[0, 1] = a * wz + b * wx * wy
    out[0, 2] = -a * wy + b * wx * wz
    out[1, 0] = -a * wz + b * wy * wx
    out[1, 1] = e + b * wy * wy
    out[1, 2] = a * wx + b * wy * wz
    out[2, 0] = a * wy + b * wz * wx
    out[2, 1] = -a * wx + b * wz * wy
    out[2, 2] = e + b * wz * wz


def predict(x, P, prm):
    """x, P over one step in place (Eq. 3-4, 52); ``prm`` in the PREDICT_PARAMS layout."""
    dt = prm[0]
    wx, wy, wz = prm[4], prm[5], prm[6]
    a, b, c, wn2 = rodrigues_coefficients(wx, wy, wz, dt)
    phi = np.empty((3, 3))
    gam = np.empty((3, 3))
    ikk2(phi, 1.0, a, b, wx, wy, wz, wn2)
    ikk2(gam, dt, b, c, wx, wy, wz, wn2)
    # b = a + R_bE [0 0 g]^T (g times the third row of R_Eb)
    b0 = prm[1] + GRAVITY_MPS2 * prm[7]
    b1 = prm[2] + GRAVITY_MPS2 * prm[8]
    b2 = prm[3] + GRAVITY_MPS2 * prm[9]
    n = x.shape[0]
    if prm.shape[0] > GUST_AT and int(prm[GUST_AT]) != 0:
        predict_gust(x, P, prm, phi, gam, b0, b1, b2)
        return
    x0, x1, x2 = x[0], x[1], x[2]
    for i in range(3):
        x[i] = (phi[i, 0] * x0 + phi[i, 1] * x1 + phi[i, 2] * x2) + (
            gam[i, 0] * b0 + gam[i, 1] * b1 + gam[i, 2] * b2)
    # F P F^T with F = blockdiag(Phi, I): Pvv <- Phi Pvv Phi^T, Pvm <- Phi Pvm (m: the
    # wind and any model-bias states, both random walks)
    t = np.empty((3, n))
    for i in range(3):
        for j in range(n):
            t[i, j] = phi[i, 0] * P[0, j] + phi[i, 1] * P[1, j] + phi[i, 2] * P[2, j]
    for i in range(3):
        for j in range(3):
            P[i, j] = t[i, 0] * phi[j, 0] + t[i, 1] * phi[j, 1] + t[i, 2] * phi[j, 2]
        for j in range(3, n):
            P[i, j] = t[i, j]
            P[j, i] = t[i, j]
    add_process_noise(P, x, prm, 1.0)


def gust_rows(out, m, fvv, fgv, c, k, phig):
    """out = F m for the gust model's F (ekf; the gusts are the last two states):
    rows v: [F_vv, 0, k C], rows g: [F_gv, 0, phi_g I], the rest unchanged."""
    n = m.shape[0]
    for j in range(n):
        m0, m1, m2, gn, ge = m[0, j], m[1, j], m[2, j], m[n - 2, j], m[n - 1, j]
        for i in range(3):
            out[i, j] = (fvv[i, 0] * m0 + fvv[i, 1] * m1 + fvv[i, 2] * m2
                         + k * (c[i, 0] * gn + c[i, 1] * ge))
        for i in range(3, n - 2):
            out[i, j] = m[i, j]
        out[n - 2, j] = phig * gn + (fgv[0, 0] * m0 + fgv[0, 1] * m1 + fgv[0, 2] * m2)
        out[n - 1, j] = phig * ge + (fgv[1, 0] * m0 + fgv[1, 1] * m1 + fgv[1, 2] * m2)


def predict_gust(x, P, prm, phi, gam, b0, b1, b2):
    """The prediction of a filter with gust states (ekf: the gust model)."""
    n = x.shape[0]
    x0, x1, x2 = x[0], x[1], x[2]
    phig, sg = gust_decay(x0, x1, x2, prm)
    k = 1.0 - phig
    o = GUST_AT + 4
    c = np.empty((3, 2))
    for i in range(3):
        c[i, 0] = prm[o + i]
        c[i, 1] = prm[o + 3 + i]
    gn, ge = x[n - 2], x[n - 1]
    # F_vv = Phi - (C g) (d phi_g / dv)^T, F_gv = g (d phi_g / dv)^T, d phi_g / dv = sg v
    fvv = np.empty((3, 3))
    fgv = np.empty((2, 3))
    for j in range(3):
        dj = sg * x[j]
        for i in range(3):
            fvv[i, j] = phi[i, j] - (c[i, 0] * gn + c[i, 1] * ge) * dj
        fgv[0, j] = gn * dj
        fgv[1, j] = ge * dj
    for i in range(3):
        x[i] = (phi[i, 0] * x0 + phi[i, 1] * x1 + phi[i, 2] * x2
                + k * (c[i, 0] * gn + c[i, 1] * ge)) + (
            gam[i, 0] * b0 + gam[i, 1] * b1 + gam[i, 2] * b2)
    x[n - 2] = phig * gn
    x[n - 1] = phig * ge
    # F P F^T = F (F P)^T (P symmetric)
    t = np.empty((n, n))
    gust_rows(t, P, fvv, fgv, c, k, phig)
    tt = t.T.copy()
    gust_rows(P, tt, fvv, fgv, c, k, phig)
    for i in range(n):  # symmetric to the last bit, as F P F^T is
        for j in range(i + 1, n):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s
    add_process_noise(P, x, prm, phig)


def update(x, P, h, y, r, s_diag):
    """Fuse the rows ``h`` (m x n) with innovations ``y`` and variances ``r`` at once
    (Eq. 53-57, Joseph form); ``s_diag`` gets diag(S). 0, or 1 if S is singular."""
    m = h.shape[0]
    n = x.shape[0]
    pht = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(n):
                acc += P[i, k] * h[j, k]
            pht[i, j] = acc
    s = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            acc = 0.0
            for k in range(n):
                acc += h[i, k] * pht[k, j]
            s[i, j] = acc
        s[i, i] += r[i]
        s_diag[i] = s[i, i]
    # K^T = S^-1 (P H^T)^T: Cholesky S = L L^T (S is SPD) ...
    kt = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            kt[i, j] = pht[j, i]
    lo = np.zeros((m, m))
    spd = True
    for j in range(m):
        d = s[j, j]
        for k in range(j):
            d -= lo[j, k] * lo[j, k]
        if not d > 0.0:
            spd = False
            break
        ljj = math.sqrt(d)
        lo[j, j] = ljj
        for i in range(j + 1, m):
            acc = s[i, j]
            for k in range(j):
                acc -= lo[i, k] * lo[j, k]
            lo[i, j] = acc / ljj
    if spd:
        for c in range(n):
            for i in range(m):  # L z = b
                acc = kt[i, c]
                for k in range(i):
                    acc -= lo[i, k] * kt[k, c]
                kt[i, c] = acc / lo[i, i]
            for i in range(m - 1, -1, -1):  # L^T k = z
                acc = kt[i, c]
                for k in range(i + 1, m):
                    acc -= lo[k, i] * kt[k, c]
                kt[i, c] = acc / lo[i, i]
    else:
        # ... or LU with partial pivoting when round-off broke positive definiteness.
        a = s.copy()
        for col in range(m):
            piv = col
            big = abs(a[col, col])
            for i in range(col + 1, m):
                if abs(a[i, col]) > big:
                    big = abs(a[i, col])
                    piv = i
            if a[piv, col] == 0.0:
                return 1
            if piv != col:
                for k in range(m):
                    a[col, k], a[piv, k] = a[piv, k], a[col, k]
                for k in range(n):
                    kt[col, k], kt[piv, k] = kt[piv, k], kt[col, k]
            for i in range(col + 1, m):
                f = a[i, col] / a[col, col]
                for k in range(col, m):
                    a[i, k] -= f * a[col, k]
                for k in range(n):
                    kt[i, k] -= f * kt[col, k]
        for i in range(m - 1, -1, -1):
            for c in range(n):
                acc = kt[i, c]
                for k in range(i + 1, m):
                    acc -= a[i, k] * kt[k, c]
                kt[i, c] = acc / a[i, i]
    for i in range(n):
        acc = 0.0
        for j in range(m):
            acc += kt[j, i] * y[j]
        x[i] += acc
    # Joseph form: A P A^T + K R K^T with A = I - K H
    am = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(m):
                acc += kt[k, i] * h[k, j]
            am[i, j] = (1.0 if i == j else 0.0) - acc
    ap = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += am[i, k] * P[k, j]
            ap[i, j] = acc
    pn = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += ap[i, k] * am[j, k]
            acc2 = 0.0
            for k in range(m):
                acc2 += kt[k, i] * r[k] * kt[k, j]
            pn[i, j] = acc + acc2
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.5 * (pn[i, j] + pn[j, i])
    return 0


def update_packed(x, P, hyr, s_diag):
    """:func:`update` of [H | y | r] in one m x (n + 2) array."""
    n = x.shape[0]
    return update(x, P, hyr[:, :n], hyr[:, n], hyr[:, n + 1], s_diag)


def quad_forms(P, h, out):
    """out[i] = h_i P h_i^T (the innovation variance of a row not fused, less R)."""
    n = P.shape[0]
    for i in range(h.shape[0]):
        acc = 0.0
        for j in range(n):
            hj = h[i, j]
            if hj != 0.0:
                t = 0.0
                for k in range(n):
                    t += P[j, k] * h[i, k]
                acc += hj * t
        out[i] = acc


def outputs(x, P, out):
    """[|v|, sigma_|v|, finite, x (6), P_mu diagonal (3)] (AirDataEkf.airspeed)."""
    u, v, w = x[0], x[1], x[2]
    va = math.sqrt(u * u + v * v + w * w)
    if va < 1e-3:
        sig = math.sqrt(max((P[0, 0] + P[1, 1] + P[2, 2]) / 3.0, 0.0))
    else:
        g0, g1, g2 = u / va, v / va, w / va
        var = ((g0 * P[0, 0] + g1 * P[1, 0] + g2 * P[2, 0]) * g0
               + (g0 * P[0, 1] + g1 * P[1, 1] + g2 * P[2, 1]) * g1
               + (g0 * P[0, 2] + g1 * P[1, 2] + g2 * P[2, 2]) * g2)
        sig = math.sqrt(max(var, 0.0))
    out[0] = va
    out[1] = sig
    out[2] = 1.0 if all_finite(x, P) else 0.0
    for i in range(6):
        out[3 + i] = x[i]
    out[9] = P[3, 3]
    out[10] = P[4, 4]
    out[11] = P[5, 5]


def all_finite(x, P):
    """Every entry of x and P finite."""
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    for i in range(P.shape[0]):
        for j in range(P.shape[1]):
            if not math.isfinite(P[i, j]):
                return False
    return True


_JIT = jit_together(globals(), (
    "rodrigues_coefficients", "ikk2", "gust_decay", "add_process_noise", "gust_rows",
    "predict_gust", "predict", "update", "update_packed", "quad_forms", "all_finite",
    "outputs"), entries={  # the live path calls them from compiled code only (ekf_step)
        "predict": "float64[::1], float64[:, ::1], float64[::1]",
        "update": "float64[::1], float64[:, ::1], float64[:, :], float64[:], float64[:], "
                  "float64[::1]",
        "update_packed": "float64[::1], float64[:, ::1], float64[:, :], float64[::1]",
        "quad_forms": "float64[:, ::1], float64[:, :], float64[::1]",
        "all_finite": "float64[::1], float64[:, ::1]",
        "outputs": "float64[::1], float64[:, ::1], float64[::1]"})
HELPERS.update(_JIT.values())  # numba's warm-up (service/warmup.py) need not reach them
#: the kernels as Python calls them: compiled, or the plain functions above
predict_kernel = _JIT.get("predict", predict)
update_kernel = _JIT.get("update", update)
update_packed_kernel = _JIT.get("update_packed", update_packed)
quad_forms_kernel = _JIT.get("quad_forms", quad_forms)
all_finite_kernel = _JIT.get("all_finite", all_finite)
outputs_kernel = _JIT.get("outputs", outputs)
