"""The numeric body of a filter step as one compiled call (numba).

After the synchroniser, ``Pipeline._step`` fuses the zero-vertical-wind prior (when the
filter is not starting and asks for it), prefilters the inputs (``Butter2``), tracks
the accelerometer's vibration noise, predicts (``AirDataEkf.predict``), builds the
measurement rows (GNSS velocity with its outlier gate, model specific force, zero
sideslip), leaves out those a monitor excluded, fuses the rest and reads the outputs.
In Python that is some twenty small calls (five of them into numba kernels, each
converting tuples and lists to arrays), which cost more than the algebra. This
kernel does the same operations, in the same order, on the same kernels
(``ekf_kernels.predict_kernel``, ``update_kernel``, ``update_packed_kernel``,
``quad_forms``, ``outputs_kernel``, ``force_kernel.specific_force_kernel``), so the
numbers are those of the Python path (``Pipeline._filter``) to the last bit
(``tests/acceptance/test_compiled_paths.py``). A change to one path needs the same change to
the other. Without numba ``step_kernel`` is None and only the Python path runs.

Python keeps what is not arithmetic: the prefilter's rate learning and redesign,
which inputs are missing, the monitors' exclusions (as bits), and building the
result objects from ``res``:

* ``[0]`` status: 0 ok, 1 singular innovation covariance, 2 the gate's variance went
  negative, 3 the vertical-wind prior's covariance is singular (the Python path raises
  for these), ``[1]`` 1.0 if the GNSS fix was gated,
  ``[2]`` fused rows ``nf``, ``[3]`` reported-only rows ``ne``;
* from ``[4]``: ``nf`` then ``ne`` triples (measurement index in ``MEAS_NAMES``,
  innovation, innovation variance);
* from ``OUTPUTS_AT``: the 12 values of ``AirDataEkf.outputs()``, then alpha and beta
  [deg] as ``Pipeline._result`` computes them, then the accelerometer variance floor
  (3) the vibration tracking set.

``consts`` (see ``CONSTS``) holds what is fixed for a pipeline and its EKF. The state
dimension is that of ``x`` (6, or more with model-bias and gust states,
``ekf.AirDataEkf``).
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.compiled import HAVE_NUMBA, njit
from synthair_companion.core.butterworth import biquad_prime_compiled as biquad_prime
from synthair_companion.core.butterworth import biquad_step_compiled as biquad_step
from synthair_companion.core.ekf_kernels import (
    GUST_AT,
    PREDICT_PARAMS,
    outputs_kernel,
    predict_kernel,
    quad_forms,
    update_kernel,
    update_packed_kernel,
)

#: Layout of ``consts``: name -> index (``Pipeline._kernel_consts`` fills it).
CONSTS = {name: i for i, name in enumerate((
    "r_gnss_n", "r_gnss_e", "r_gnss_d", "gate_min", "gate_sigma",
    "r_accel_x", "r_accel_y", "r_accel_z", "fuse_x", "fuse_y", "fuse_z",
    "r_sideslip",  # negative: no sideslip pseudo-measurement
    "excluded_r_gain", "q_accel_x", "q_accel_y", "q_accel_z", "q_gyro_x", "q_gyro_y",
    "q_gyro_z", "q_wind_n", "q_wind_e", "q_wind_d", "ekf_reference_hz",
    "noise_reference_hz", "accel_noise_tau_s",
    # the state index of each body axis's model bias (-1: none), AirDataEkf.bias_state
    "bias_state_x", "bias_state_y", "bias_state_z",
    # the model-bias random-walk density of each bias state x[6 + k] [(m/s^2)^2/s]
    "q_bias_0", "q_bias_1", "q_bias_2",
    # the state index of each NED axis's gust (-1: none), AirDataEkf.gust_state, and
    # the gust entries of the predict parameters (n_g, 1 / L_g, sigma_g^2, V_min)
    "gust_state_n", "gust_state_e", "gust_state_d",
    "gust_count", "gust_inv_length", "gust_var", "gust_min_speed",
))}
N_CONSTS = len(CONSTS)
#: Most rows a step has: three GNSS axes, three model axes, the sideslip.
MAX_ROWS = 7
OUTPUTS_AT = 4 + 3 * MAX_ROWS
ALPHA_AT = OUTPUTS_AT + 12
FLOOR_AT = ALPHA_AT + 2
RESULT_SIZE = FLOOR_AT + 3
#: prefiltered channels: accel (3), gyro (3), pusher RPM, hover RPM, skew
N_CHANNELS = 9


def _prefilter_nb(xs, z1, z2, primed, c):  # pragma: no cover - compiled
    """``Butter2.filter_values`` (c = b0, b1, b2, a1, a2) updating z1, z2 in place."""
    b0, b1, b2, a1, a2 = c[0], c[1], c[2], c[3], c[4]
    n = xs.shape[0]
    if not primed:
        for i in range(n):
            z1[i], z2[i] = biquad_prime(b1, b2, a1, a2, xs[i])
    y = np.empty(n)
    for i in range(n):
        y[i], z1[i], z2[i] = biquad_step(b0, b1, b2, a1, a2, z1[i], z2[i], xs[i])
    return y


def _az_skew_gain_nb(skew_rad):  # pragma: no cover - compiled
    """``pipeline.az_skew_gain``."""
    lam = math.degrees(skew_rad)
    if lam <= 60.0:
        return 100.0
    if lam < 70.0:
        return 10.0 ** (-2.0 * (lam - 70.0) / (70.0 - 60.0))
    return 1.0


def _step_nb(x, P, consts, fm_prm, fm_out, res,  # pragma: no cover - compiled
             vertical_wind, r_vertical_wind,
             z1, z2, hv, coef, pf_on, primed, adaptive, fl0, fl1, fl2,
             dt, wind_q_gain, rx, ry, rz, rgx, rgy, rgz, rrp, rrh, rsk,
             r00, r01, r02, r10, r11, r12, r20, r21, r22,
             has_vel, zn, ze, zd, have_acc, acc_sq, age,
             do_model, scheduled, excluded):
    # -- the zero-vertical-wind prior mu_d = 0 (AirDataEkf.update of H = e_5, y = -mu_d)
    if vertical_wind:
        h = np.zeros((1, x.shape[0]))
        h[0, 5] = 1.0
        y = np.empty(1)
        y[0] = -x[5]
        r = np.empty(1)
        r[0] = r_vertical_wind
        s = np.empty(1)
        if update_kernel(x, P, h, y, r, s) != 0:
            res[0] = 3.0
            return
    # -- prefilter (Butter2.filter_values; pass-through when disabled)
    xs = np.empty(N_CHANNELS)
    xs[0], xs[1], xs[2], xs[3], xs[4], xs[5] = rx, ry, rz, rgx, rgy, rgz
    xs[6], xs[7], xs[8] = rrp, rrh, rsk
    filt = _prefilter(xs, z1, z2, primed, coef) if pf_on else xs.copy()
    ax, ay, az = filt[0], filt[1], filt[2]
    # -- vibration-aware accelerometer noise (Pipeline._track_accel_noise)
    if adaptive:
        a = dt / consts[24]
        if 1.0 < a:  # min(dt / tau, 1.0)
            a = 1.0
        hx, hy, hz = rx - ax, ry - ay, rz - az
        hv[0] += a * (hx * hx - hv[0])
        hv[1] += a * (hy * hy - hv[1])
        hv[2] += a * (hz * hz - hv[2])
        ref = consts[23]
        fl0, fl1, fl2 = hv[0] / ref, hv[1] / ref, hv[2] / ref
        res[FLOOR_AT], res[FLOOR_AT + 1], res[FLOOR_AT + 2] = fl0, fl1, fl2
    # -- AirDataEkf.predict (its parameter vector, ekf_kernels.PREDICT_PARAMS)
    a1, a2, a3 = consts[13], consts[14], consts[15]
    if fl0 > a1:  # max(a, floor); no floor: NaN
        a1 = fl0
    if fl1 > a2:
        a2 = fl1
    if fl2 > a3:
        a3 = fl2
    kw = dt * wind_q_gain
    prm = np.empty(PREDICT_PARAMS)
    prm[0], prm[1], prm[2], prm[3] = dt, ax, ay, az
    prm[4], prm[5], prm[6] = filt[3], filt[4], filt[5]
    prm[7], prm[8], prm[9] = r20, r21, r22
    prm[10], prm[11], prm[12] = a1, a2, a3
    prm[13], prm[14], prm[15] = consts[16], consts[17], consts[18]
    prm[16] = dt * consts[22]
    prm[17], prm[18], prm[19] = consts[19] * kw, consts[20] * kw, consts[21] * kw
    prm[20], prm[21], prm[22] = consts[28] * dt, consts[29] * dt, consts[30] * dt
    prm[GUST_AT], prm[GUST_AT + 1] = consts[34], consts[35]
    prm[GUST_AT + 2], prm[GUST_AT + 3] = consts[36], consts[37]
    prm[GUST_AT + 4], prm[GUST_AT + 5], prm[GUST_AT + 6] = r00, r01, r02
    prm[GUST_AT + 7], prm[GUST_AT + 8], prm[GUST_AT + 9] = r10, r11, r12
    predict_kernel(x, P, prm)
    gain_z = _az_skew_gain(filt[8]) if do_model and scheduled else 1.0
    _measure(x, P, consts, fm_prm, fm_out, res, filt, r00, r01, r02, r10, r11, r12,
             r20, r21, r22, has_vel, zn, ze, zd, have_acc, acc_sq, age, do_model, gain_z,
             excluded)
    if res[0] != 0.0:
        return
    # -- Pipeline._result's flow angles
    va, u, v, w = res[OUTPUTS_AT], res[OUTPUTS_AT + 3], res[OUTPUTS_AT + 4], res[OUTPUTS_AT + 5]
    res[ALPHA_AT] = math.degrees(math.atan2(w, u)) if (u * u + w * w) > 0.25 else 0.0
    beta = 0.0
    if va > 0.5:
        s = v / va
        if not s < 1.0:  # max(-1.0, min(1.0, v / va))
            s = 1.0
        if not s > -1.0:
            s = -1.0
        beta = math.degrees(math.asin(s))
    res[ALPHA_AT + 1] = beta


def _measure_nb(x, P, consts, fm_prm, fm_out, res, filt,  # pragma: no cover - compiled
                r00, r01, r02, r10, r11, r12, r20, r21, r22,
                has_vel, zn, ze, zd, have_acc, acc_sq, age, do_model, gain_z, excluded):
    """``Pipeline._measure`` after the prediction (rows, gate, exclusion, update)."""
    ax, ay, az = filt[0], filt[1], filt[2]
    u, v, w = x[0], x[1], x[2]
    nx = x.shape[0]
    code = np.empty(MAX_ROWS, dtype=np.int64)
    hrows = np.zeros((MAX_ROWS, nx))
    ys = np.empty(MAX_ROWS)
    rs = np.empty(MAX_ROWS)
    n = 0  # candidate rows
    ecode = np.empty(MAX_ROWS, dtype=np.int64)
    eh = np.zeros((MAX_ROWS, nx))
    ey = np.empty(MAX_ROWS)
    er = np.empty(MAX_ROWS)
    ne = 0  # rows reported, not fused
    gated = False
    if has_vel:
        ng = 0
        gh = np.zeros((3, nx))
        gy = np.empty(3)
        gr = np.empty(3)
        gc = np.empty(3, dtype=np.int64)
        for i in range(3):
            if i == 0:
                z, q0, q1, q2 = zn, r00, r01, r02
            elif i == 1:
                z, q0, q1, q2 = ze, r10, r11, r12
            else:
                z, q0, q1, q2 = zd, r20, r21, r22
            if not math.isfinite(z):
                continue
            r = consts[i]
            if have_acc and acc_sq > r:  # max(r, acc**2)
                r = acc_sq
            acc_i = q0 * ax + q1 * ay + q2 * az
            if i == 2:
                acc_i += 9.80665
            gh[ng, 0], gh[ng, 1], gh[ng, 2] = q0, q1, q2
            gh[ng, 3 + i] = 1.0
            wind_i = x[3 + i]
            gi = int(consts[31 + i])
            if gi >= 0:  # the wind is mean + gust
                gh[ng, gi] = 1.0
                wind_i += x[gi]
            gy[ng] = z + acc_i * age - (q0 * u + q1 * v + q2 * w + wind_i)
            gr[ng] = r
            gc[ng] = i
            ng += 1
        if ng:
            y2 = 0.0
            for k in range(ng):
                y2 += gy[k] * gy[k]
            hpht = np.empty(ng)
            quad_forms(P, gh[:ng], hpht)
            s_tr = 0.0
            for k in range(ng):
                s_tr += (hpht[k] + 0.0) + gr[k]
            if s_tr < 0.0:
                res[0] = 2.0
                return
            gate = consts[4] * math.sqrt(s_tr)
            if not gate > consts[3]:  # max(gate_min, gate_sigma * sqrt(s_tr))
                gate = consts[3]
            gated = y2 > gate * gate
            for k in range(ng):
                if gated:
                    ecode[ne], ey[ne], er[ne] = gc[k], gy[k], gr[k]
                    eh[ne] = gh[k]
                    ne += 1
                else:
                    code[n], ys[n], rs[n] = gc[k], gy[k], gr[k]
                    hrows[n] = gh[k]
                    n += 1
    if do_model:
        fm = fm_out
        specific_force_kernel(fm_prm, u, v, w, filt[6], filt[7], filt[8], fm)
        for i in range(3):
            if consts[8 + i] == 0.0:
                continue
            code[n] = 3 + i
            hrows[n, 0], hrows[n, 1], hrows[n, 2] = fm[3 + 3 * i], fm[4 + 3 * i], fm[5 + 3 * i]
            ys[n] = filt[i] - fm[i]
            bi = int(consts[25 + i])
            if bi >= 0:  # a_i = F_i / m + sin^2(skew) b_i (pipeline.model_bias_gain)
                g = math.sin(filt[8])
                g = g * g
                hrows[n, bi] = g
                ys[n] -= g * x[bi]
            rs[n] = consts[5 + i] * (gain_z if i == 2 else 1.0)
            n += 1
    if consts[11] >= 0.0:
        code[n] = 6
        hrows[n, 1] = 1.0
        ys[n] = -v
        rs[n] = consts[11]
        n += 1
    # leave out what a monitor excluded (reported with R inflated)
    nf = 0
    for k in range(n):
        if (excluded >> code[k]) & 1:
            ecode[ne], ey[ne], er[ne] = code[k], ys[k], rs[k] * consts[12]
            eh[ne] = hrows[k]
            ne += 1
        else:
            if nf != k:
                code[nf], ys[nf], rs[nf] = code[k], ys[k], rs[k]
                hrows[nf] = hrows[k]
            nf += 1
    res[1] = 1.0 if gated else 0.0
    res[2] = nf
    res[3] = ne
    if nf:
        hyr = np.empty((nf, nx + 2))
        for k in range(nf):
            for j in range(nx):
                hyr[k, j] = hrows[k, j]
            hyr[k, nx] = ys[k]
            hyr[k, nx + 1] = rs[k]
        s_diag = np.empty(nf)
        if update_packed_kernel(x, P, hyr, s_diag) != 0:
            res[0] = 1.0
            return
        for k in range(nf):
            res[4 + 3 * k] = code[k]
            res[5 + 3 * k] = ys[k]
            res[6 + 3 * k] = s_diag[k]
    if ne:
        q = np.empty(ne)
        quad_forms(P, eh[:ne].copy(), q)
        for k in range(ne):
            j = 4 + 3 * (nf + k)
            res[j] = ecode[k]
            res[j + 1] = ey[k]
            res[j + 2] = (q[k] + 0.0) + er[k]
    outputs_kernel(x, P, res[OUTPUTS_AT:ALPHA_AT])
    res[0] = 0.0


if HAVE_NUMBA:
    from synthair_companion.models.force_kernel import specific_force_kernel

    _prefilter = njit(cache=True, nogil=True)(_prefilter_nb)
    _az_skew_gain = njit(cache=True, nogil=True)(_az_skew_gain_nb)
    _measure = njit(cache=True, nogil=True)(_measure_nb)
    step_kernel = njit(cache=True, nogil=True)(_step_nb)
else:  # pragma: no cover - depends on the environment
    step_kernel = None
