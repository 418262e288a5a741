"""One filter step of the air data EKF, measurements included: one implementation,
compiled by numba where it can run (``step_kernel``), plain Python elsewhere. It stays
one module of about 450 lines: its stages share the array layouts below, and the step
is one compilation unit (its algebra is ``ekf_kernels.py``, its force model
``models/force_model.py``).

In order (``step``):

1. the zero-vertical-wind prior mu_d = 0 (variance ``r_vertical_wind``; under the
   Eq. 38 schedule ``r_vertical_wind x 100 / K_az(skew)``, see :func:`vertical_prior`),
   except on the step that (re)starts the filter;
2. the 5 Hz 2nd-order Butterworth prefilter (paper Section V) on accel, gyro and the
   model inputs, its rate learnt from the step intervals (``butterworth.learn_rate``);
3. the accelerometer's vibration noise: the running variance of what the prefilter
   removed floors q_accel (``FilterSection.adaptive_accel_noise``);
4. the prediction (``ekf_kernels.predict``, Eq. 3-4, 52);
5. the measurement rows (:func:`measure`): GNSS velocity (Eq. 2) carried to the step
   time, with its outlier gate; the model specific force (Eq. 30-32) with the Eq. 38
   a_z schedule and the model-bias states; the zero-sideslip pseudo-measurement;
6. the rows a monitor excluded are reported with R x ``excluded_r_gain``, the rest
   fused in one Joseph update (``ekf_kernels.update_packed``, Eq. 53-57);
7. the outputs and the flow angles.

Arrays (layouts below): ``consts`` what is fixed for a filter (``CONSTS``), ``fs`` the
step's own state (prefilter, vibration noise; ``FS``), ``inp`` this step's inputs
(``INP``), ``res`` what it returns:

* ``res[0]`` status: 0 ok, 1 singular innovation covariance, 2 the gate's variance
  went negative, 3 the vertical-wind prior's covariance is singular; ``res[1]`` 1.0 if
  the GNSS fix was gated, ``res[2]`` fused rows ``nf``, ``res[3]`` reported-only ``ne``;
* from ``res[4]``: ``nf`` then ``ne`` triples (index in ``MEAS_NAMES``, innovation,
  innovation variance);
* from ``OUTPUTS_AT``: the 12 values of ``ekf_kernels.outputs``, then alpha and beta
  [deg].
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.compiled import jit_together
from synthair_companion.core.butterworth import (
    LP_RATE,
    biquad_prime,
    biquad_step,
    butter2_design,
    learn_rate,
)
from synthair_companion.core.ekf_kernels import (
    GRAVITY_MPS2,
    GUST_AT,
    PREDICT_PARAMS,
    outputs,
    predict,
    quad_forms,
    update,
    update_packed,
)
from synthair_companion.models.force_model import specific_force

#: Measurement names, by the index the step reports them with.
MEAS_NAMES = ("gnss_n", "gnss_e", "gnss_d", "accel_x", "accel_y", "accel_z", "sideslip")


def _layout(*names: str) -> dict[str, int]:
    return {name: i for i, name in enumerate(names)}


#: ``consts``: name -> index (``ekf.AirDataEkf`` fills it).
CONSTS = _layout(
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
    # the prefilter's cutoff [Hz] (negative: none) and its cap as a fraction of the rate
    "prefilter_hz", "prefilter_max_fraction",
    "adaptive_accel_noise",  # 1: the vibration noise floors q_accel
    # the vertical-wind prior: 0 none, 1 with variance r_vertical_wind, 2 scheduled
    "vertical_prior", "r_vertical_wind",
    "az_schedule",  # 1: Eq. 38 on the a_z row
)
N_CONSTS = len(CONSTS)
_C = CONSTS
# the consts the kernel reads, by name (numba folds the module-level integers)
C_RG, C_GATE_MIN, C_GATE_SIGMA, C_RA, C_FUSE = 0, 3, 4, 5, 8
C_SIDESLIP, C_EXCL_GAIN, C_QA, C_QG, C_QW = 11, 12, 13, 16, 19
C_EKF_HZ, C_NOISE_HZ, C_NOISE_TAU, C_BIAS_STATE, C_QB, C_GUST_STATE = 22, 23, 24, 25, 28, 31
C_GUST = 34
C_PF_HZ, C_PF_FRACTION, C_ADAPTIVE = 38, 39, 40
C_VW_MODE, C_R_VW, C_AZ_SCHEDULE = 41, 42, 43
assert (_C["r_accel_x"], _C["fuse_x"], _C["gust_state_n"], _C["gust_count"],
        _C["prefilter_hz"], _C["vertical_prior"], _C["az_schedule"]) == (
    C_RA, C_FUSE, C_GUST_STATE, C_GUST, C_PF_HZ, C_VW_MODE, C_AZ_SCHEDULE)

#: prefiltered channels: accel (3), gyro (3), pusher RPM, hover RPM, skew
N_CHANNELS = 9
#: ``fs``: the learnt rate (butterworth.learn_rate's four slots, at 0), the biquad's
#: coefficients, whether it is designed and primed, its state per channel, the
#: running variance of the accelerometer's high-frequency part.
FS_COEF, FS_DESIGNED, FS_PRIMED = 4, 9, 10
FS_Z1 = 11
FS_Z2 = FS_Z1 + N_CHANNELS
FS_HF_VAR = FS_Z2 + N_CHANNELS
FS_SIZE = FS_HF_VAR + 3

#: ``inp``: dt, the wind-noise gain, the raw accel, gyro, pusher and hover RPM and skew,
#: R_Eb row-major, the GNSS fix (present, NED velocity, its accuracy squared if known,
#: its age), whether the model's inputs are there, the exclusion bits (bit k:
#: MEAS_NAMES[k]), the sideslip row on, the vertical-wind prior allowed (not a start).
INP = _layout(
    "dt", "wind_q_gain", "ax", "ay", "az", "gx", "gy", "gz", "rpm_p", "rpm_h", "skew",
    "r00", "r01", "r02", "r10", "r11", "r12", "r20", "r21", "r22",
    "has_vel", "vn", "ve", "vd", "have_acc", "acc_sq", "age",
    "do_model", "excluded", "sideslip_on", "prior_allowed",
)
N_INP = len(INP)
I_RAW, I_R = 2, 11
I_HAS_VEL, I_VEL, I_HAVE_ACC, I_ACC_SQ, I_AGE = 20, 21, 24, 25, 26
I_DO_MODEL, I_EXCLUDED, I_SIDESLIP_ON, I_PRIOR = 27, 28, 29, 30
assert (INP["rpm_p"], INP["r00"], INP["has_vel"], INP["do_model"], INP["prior_allowed"]) == (
    I_RAW + 6, I_R, I_HAS_VEL, I_DO_MODEL, I_PRIOR)

#: Most rows a step has: three GNSS axes, three model axes, the sideslip.
MAX_ROWS = 7
OUTPUTS_AT = 4 + 3 * MAX_ROWS
ALPHA_AT = OUTPUTS_AT + 12
RESULT_SIZE = ALPHA_AT + 2

#: Eq. 38's a_z covariance gain at and below 60 deg of skew.
AZ_GAIN_HOVER = 100.0


def az_skew_gain(skew_rad):
    """Paper Eq. 38: a_z covariance gain 10^2 up to 60 deg skew, log-linear to 1 at 70."""
    lam = math.degrees(skew_rad)
    if lam <= 60.0:
        return AZ_GAIN_HOVER
    if lam < 70.0:
        return 10.0 ** (-2.0 * (lam - 70.0) / (70.0 - 60.0))
    return 1.0


def model_bias_gain(skew_rad):
    """g(Lambda) = sin^2(Lambda) in a_i = F_i / m + g b_i: the bias stands for the
    error of the forward-flight terms (Eq. 7, 13, 27-29) and is scaled like the wing's
    own skew factor, full at 90 deg, zero in hover where the hover rotors' weak
    airspeed sensitivity would make a bias and the airspeed indistinguishable
    (docs/accuracy.md). Vehicles without a skew input have 90 deg: g = 1."""
    s = math.sin(skew_rad)
    return s * s


def vertical_prior(consts, skew_rad):
    """The variance of the zero-vertical-wind prior this step, or -1 (none). Where
    only the prior separates w from mu_d (no a_z model) it is ``r_vertical_wind``; a
    fused a_z model without a schedule needs none; under the Eq. 38 schedule it is
    r_vertical_wind x 100 / K_az, the inverse of the a_z de-weighting, so it is itself
    in hover and negligible in forward flight (a prior switched off at 70 deg would
    leave the vertical channel overconfident just as a biased a_z takes over)."""
    mode = consts[C_VW_MODE]
    if mode == 1.0:
        return consts[C_R_VW]
    if mode == 2.0:
        return consts[C_R_VW] * AZ_GAIN_HOVER / az_skew_gain(skew_rad)
    return -1.0


def prefilter(consts, fs, inp, dt, out):
    """The prefilter of the raw channels into ``out`` (pass-through without a cutoff):
    the rate learnt from dt, the filter designed anew (and primed again) when it moves,
    the cutoff capped at ``prefilter_max_fraction`` of it (a 5 Hz cutoff cannot run on
    a 10 Hz stream); the first sample primes the state at steady state."""
    if learn_rate(fs, 0, dt) and consts[C_PF_HZ] > 0.0:
        rate = fs[LP_RATE]
        fc = consts[C_PF_FRACTION] * rate
        if not fc < consts[C_PF_HZ]:  # min(cutoff, fraction * rate)
            fc = consts[C_PF_HZ]
        b0, b1, b2, a1, a2 = butter2_design(fc, rate)
        fs[FS_COEF], fs[FS_COEF + 1], fs[FS_COEF + 2] = b0, b1, b2
        fs[FS_COEF + 3], fs[FS_COEF + 4] = a1, a2
        fs[FS_DESIGNED], fs[FS_PRIMED] = 1.0, 0.0
    if fs[FS_DESIGNED] == 0.0:
        for i in range(N_CHANNELS):
            out[i] = inp[I_RAW + i]
        return
    b0, b1, b2 = fs[FS_COEF], fs[FS_COEF + 1], fs[FS_COEF + 2]
    a1, a2 = fs[FS_COEF + 3], fs[FS_COEF + 4]
    if fs[FS_PRIMED] == 0.0:
        for i in range(N_CHANNELS):
            fs[FS_Z1 + i], fs[FS_Z2 + i] = biquad_prime(b1, b2, a1, a2, inp[I_RAW + i])
        fs[FS_PRIMED] = 1.0
    for i in range(N_CHANNELS):
        out[i], fs[FS_Z1 + i], fs[FS_Z2 + i] = biquad_step(
            b0, b1, b2, a1, a2, fs[FS_Z1 + i], fs[FS_Z2 + i], inp[I_RAW + i])


def step(x, P, consts, fs, fm_prm, inp, res):
    """One filter step (the module docstring's order) on x, P and fs in place."""
    res[0] = 0.0
    dt = inp[0]
    if inp[I_PRIOR] != 0.0:
        r_vw = vertical_prior(consts, inp[I_RAW + 8])
        if r_vw > 0.0:  # mu_d = 0: H = e_5, y = -mu_d
            h = np.zeros((1, x.shape[0]))
            h[0, 5] = 1.0
            y = np.empty(1)
            y[0] = -x[5]
            r = np.empty(1)
            r[0] = r_vw
            s = np.empty(1)
            if update(x, P, h, y, r, s) != 0:
                res[0] = 3.0
                return
    filt = np.empty(N_CHANNELS)
    prefilter(consts, fs, inp, dt, filt)
    ax, ay, az = filt[0], filt[1], filt[2]
    # the accel variance: q_accel, floored by the vibration noise (a velocity variance
    # per reference step, q_accel's unit: the high-frequency variance / reference rate)
    a1, a2, a3 = consts[C_QA], consts[C_QA + 1], consts[C_QA + 2]
    if consts[C_ADAPTIVE] != 0.0:
        k = dt / consts[C_NOISE_TAU]
        if 1.0 < k:  # min(dt / tau, 1)
            k = 1.0
        hv = FS_HF_VAR
        for i in range(3):
            hf = inp[I_RAW + i] - filt[i]
            fs[hv + i] += k * (hf * hf - fs[hv + i])
        ref = consts[C_NOISE_HZ]
        fl0, fl1, fl2 = fs[hv] / ref, fs[hv + 1] / ref, fs[hv + 2] / ref
        if fl0 > a1:  # max(q, floor)
            a1 = fl0
        if fl1 > a2:
            a2 = fl1
        if fl2 > a3:
            a3 = fl2
    kw = dt * inp[1]
    prm = np.empty(PREDICT_PARAMS)
    prm[0], prm[1], prm[2], prm[3] = dt, ax, ay, az
    prm[4], prm[5], prm[6] = filt[3], filt[4], filt[5]
    prm[7], prm[8], prm[9] = inp[I_R + 6], inp[I_R + 7], inp[I_R + 8]
    prm[10], prm[11], prm[12] = a1, a2, a3
    prm[13], prm[14], prm[15] = consts[C_QG], consts[C_QG + 1], consts[C_QG + 2]
    prm[16] = dt * consts[C_EKF_HZ]
    prm[17], prm[18] = consts[C_QW] * kw, consts[C_QW + 1] * kw
    prm[19] = consts[C_QW + 2] * kw
    prm[20], prm[21] = consts[C_QB] * dt, consts[C_QB + 1] * dt
    prm[22] = consts[C_QB + 2] * dt
    for i in range(4):
        prm[GUST_AT + i] = consts[C_GUST + i]
    for i in range(6):  # the first two rows of R_Eb (C = R_Eb^T [e_n e_e])
        prm[GUST_AT + 4 + i] = inp[I_R + i]
    predict(x, P, prm)
    measure(x, P, consts, fm_prm, inp, filt, res)
    if res[0] != 0.0:
        return
    # the flow angles [deg]: alpha = atan2(w, u), beta = asin(v / Va)
    at = OUTPUTS_AT
    va, u, v, w = res[at], res[at + 3], res[at + 4], res[at + 5]
    res[ALPHA_AT] = math.degrees(math.atan2(w, u)) if (u * u + w * w) > 0.25 else 0.0
    beta = 0.0
    if va > 0.5:
        s = v / va
        if not s < 1.0:  # clamp to [-1, 1]
            s = 1.0
        if not s > -1.0:
            s = -1.0
        beta = math.degrees(math.asin(s))
    res[ALPHA_AT + 1] = beta


def gnss_rows(x, P, consts, inp, ax, ay, az, gh, gy, gr, gc):
    """The GNSS velocity rows (Eq. 2): h = R_Eb [u v w]^T + mu (+ g_i on an axis with
    a gust state), H = [R_Eb, I, 0, E_g]; the fix carried from its own time to the step
    time with the measured kinematic acceleration a_ned = R_Eb a + g. R is r_gnss or
    the fix's own accuracy squared, whichever is larger. Rows into gh, gy, gr, gc (the
    axis); returns how many (a NaN axis, such as a missing vertical, has none)."""
    u, v, w = x[0], x[1], x[2]
    ng = 0
    for i in range(3):
        z = inp[I_VEL + i]
        if not math.isfinite(z):
            continue
        q0, q1, q2 = inp[I_R + 3 * i], inp[I_R + 3 * i + 1], inp[I_R + 3 * i + 2]
        r = consts[C_RG + i]
        if inp[I_HAVE_ACC] != 0.0 and inp[I_ACC_SQ] > r:
            r = inp[I_ACC_SQ]
        acc_i = q0 * ax + q1 * ay + q2 * az
        if i == 2:
            acc_i += GRAVITY_MPS2
        for j in range(gh.shape[1]):
            gh[ng, j] = 0.0
        gh[ng, 0], gh[ng, 1], gh[ng, 2] = q0, q1, q2
        gh[ng, 3 + i] = 1.0
        wind_i = x[3 + i]
        gi = int(consts[C_GUST_STATE + i])
        if gi >= 0:  # the wind is mean + gust
            gh[ng, gi] = 1.0
            wind_i += x[gi]
        gy[ng] = z + acc_i * inp[I_AGE] - (q0 * u + q1 * v + q2 * w + wind_i)
        gr[ng] = r
        gc[ng] = i
        ng += 1
    return ng


def gnss_gated(P, consts, gh, gy, gr, ng):
    """The outlier gate on the fix: |y|^2 > max(gate_min, gate_sigma sqrt(tr S))^2.
    1 gated, 0 not, -1 if tr S < 0 (round-off broke P)."""
    y2 = 0.0
    for k in range(ng):
        y2 += gy[k] * gy[k]
    hpht = np.empty(ng)
    quad_forms(P, gh[:ng], hpht)
    s_tr = 0.0
    for k in range(ng):
        s_tr += (hpht[k] + 0.0) + gr[k]
    if s_tr < 0.0:
        return -1
    gate = consts[C_GATE_SIGMA] * math.sqrt(s_tr)
    if not gate > consts[C_GATE_MIN]:
        gate = consts[C_GATE_MIN]
    return 1 if y2 > gate * gate else 0


def model_rows(x, consts, fm_prm, filt, hrows, ys, rs, code, n):
    """The model specific-force rows (Eq. 30-32) of the fused axes, appended from row
    ``n``: y = a_i - F_i(v) / m, H = [dF_i/dv / m, 0]; with a model-bias state b_i
    a_i = F_i / m + g b_i (:func:`model_bias_gain`); the a_z row's R times K_az
    (Eq. 38) under the schedule. Returns the new row count."""
    fm = np.empty(12)
    specific_force(fm_prm, x[0], x[1], x[2], filt[6], filt[7], filt[8], fm)
    gain_z = az_skew_gain(filt[8]) if consts[C_AZ_SCHEDULE] != 0.0 else 1.0
    for i in range(3):
        if consts[C_FUSE + i] == 0.0:
            continue
        code[n] = 3 + i
        for j in range(hrows.shape[1]):
            hrows[n, j] = 0.0
        hrows[n, 0], hrows[n, 1], hrows[n, 2] = fm[3 + 3 * i], fm[4 + 3 * i], fm[5 + 3 * i]
        ys[n] = filt[i] - fm[i]
        bi = int(consts[C_BIAS_STATE + i])
        if bi >= 0:
            g = model_bias_gain(filt[8])
            hrows[n, bi] = g
            ys[n] -= g * x[bi]
        rs[n] = consts[C_RA + i] * (gain_z if i == 2 else 1.0)
        n += 1
    return n


def measure(x, P, consts, fm_prm, inp, filt, res):
    """The rows (GNSS, gated as a whole; model; sideslip), the excluded ones left out
    and reported with R inflated, the rest fused; the outputs into ``res``."""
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
    gated = 0
    if inp[I_HAS_VEL] != 0.0:
        gh = np.zeros((3, nx))
        gy = np.empty(3)
        gr = np.empty(3)
        gc = np.empty(3, dtype=np.int64)
        ng = gnss_rows(x, P, consts, inp, filt[0], filt[1], filt[2], gh, gy, gr, gc)
        if ng:
            gated = gnss_gated(P, consts, gh, gy, gr, ng)
            if gated < 0:
                res[0] = 2.0
                return
            for k in range(ng):
                if gated:
                    ecode[ne], ey[ne], er[ne] = gc[k], gy[k], gr[k]
                    eh[ne] = gh[k]
                    ne += 1
                else:
                    code[n], ys[n], rs[n] = gc[k], gy[k], gr[k]
                    hrows[n] = gh[k]
                    n += 1
    if inp[I_DO_MODEL] != 0.0:
        n = model_rows(x, consts, fm_prm, filt, hrows, ys, rs, code, n)
    if consts[C_SIDESLIP] >= 0.0 and inp[I_SIDESLIP_ON] != 0.0:  # v = 0, wing-borne
        code[n] = 6
        for j in range(nx):
            hrows[n, j] = 0.0
        hrows[n, 1] = 1.0
        ys[n] = -x[1]
        rs[n] = consts[C_SIDESLIP]
        n += 1
    excluded = int(inp[I_EXCLUDED])
    nf = 0
    for k in range(n):
        if (excluded >> code[k]) & 1:
            ecode[ne], ey[ne], er[ne] = code[k], ys[k], rs[k] * consts[C_EXCL_GAIN]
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
        if update_packed(x, P, hyr, s_diag) != 0:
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
    outputs(x, P, res[OUTPUTS_AT:ALPHA_AT])


_JIT = jit_together(globals(), (
    "az_skew_gain", "model_bias_gain", "vertical_prior", "prefilter", "gnss_rows",
    "gnss_gated", "model_rows", "measure", "step"),
    entries={"step": "float64[::1], float64[:, ::1]" + ", float64[::1]" * 5})
#: :func:`step` as Python calls it: compiled, or the plain function
step_kernel = _JIT.get("step", step)
