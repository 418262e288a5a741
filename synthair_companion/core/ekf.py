"""The synthetic air data EKF (paper Section V and Appendix B, Eq. 42-57).

State  x = [u, v, w, mu_n, mu_e, mu_d]  (body FRD air velocity [m/s], NED wind [m/s]),
       optionally followed by model-bias states b_i [m/s^2], one per body axis i in
       ``bias_axes`` (``NoiseSection.q_model_bias``), then optionally by north and east
       gust states g_n, g_e [m/s] (``gust_axes`` (0, 1), ``NoiseSection.gust_sigma_mps``):
       the wind is then mu + (g_n, g_e, 0), a slowly varying mean plus a gust
Inputs   accelerometer a (specific force, FRD) [m/s^2], gyro omega [rad/s], attitude
         R_Eb, and the force model's actuator inputs.
Measurements (any subset per step; ``ekf_step``)
  * GNSS NED velocity, Eq. 2:  V^E = R_Eb [u v w]^T + mu  (+ g_j on a gust axis j)
  * model specific force, Eq. 30-32:  a_m = F(u, v, w, inputs) / m, per body axis;
    with a bias state on axis i:  a_i = F_i(u, v, w, inputs) / m + sin^2(Lambda) b_i
  * zero sideslip pseudo-measurement (kinematic variant):  v = 0
  * zero vertical wind prior:  mu_d = 0

Prediction, Eq. 3-4 with constant omega and b = R_bE g + a over the step, solved
exactly rather than by the Euler step of Eq. 51:

  v(t + dt) = exp(-[omega]x dt) v(t) + Gamma b,   Gamma = int_0^dt exp(-[omega]x s) ds
  mu(t + dt) = mu(t),  b_i(t + dt) = b_i(t)   (random walks: q_wind dt, q_b dt)
  g(t + dt) = phi_g g(t) + n,   phi_g = exp(-V dt / L_g),   E[n n^T] = q_g I,
                                q_g = sigma_g^2 (1 - phi_g^2)
  v(t + dt) = ... + (1 - phi_g) C g(t) - C n,   C = R_Eb^T [e_n e_e]

so F = blockdiag(exp(-[omega]x dt), I) is exact without gust states. With them F has
the rows v: [Phi - (C g) (d phi_g/dv)^T, 0, 0, (1 - phi_g) C] and
g: [g (d phi_g/dv)^T, 0, 0, phi_g I] (d phi_g / dv = -phi_g dt v / (L_g |v|), zero
where V = max(|v|, V_min) is floored). The gust is a first-order Gauss-Markov process
(Dryden, frozen turbulence; Wenz & Johansen Eq. 11-15) that changes the air velocity,
not the ground velocity: when it decays or is driven the air velocity takes the
opposite change, so R_Eb v + mu + E g, what GNSS measures, stays as the accelerometer
integrated it. Why the gust and model-bias states exist, and what they were measured
to do: docs/accuracy.md.

Process noise (Eq. 36, 48): accelerometer noise enters v directly; gyro noise as
v x w_omega (L_omega = [v]x). The update is the Joseph form
P = (I - KH) P (I - KH)^T + K R K^T, symmetrised (the public C++ port's plain
(I - KH) P is one of the defects listed in vsqp_model.md).

:class:`AirDataEkf` holds x, P and what is fixed for the filter; a step is one call of
``ekf_step.step_kernel`` (the algebra in ``ekf_kernels``), compiled or plain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synthair_companion.core import ekf_step as E
from synthair_companion.core.ekf_kernels import (
    GRAVITY_MPS2,
    GUST_AT,
    MAX_BIAS_STATES,
    PREDICT_PARAMS,
    all_finite_kernel,
    ikk2,
    outputs_kernel,
    predict_kernel,
    rodrigues_coefficients,
    update_kernel,
)
from synthair_companion.core.ekf_step import MEAS_NAMES, N_CONSTS, step_kernel
from synthair_companion.core.frames import Mat3
from synthair_companion.models.force_model import N_PARAMS, ForceModel, pack_params

__all__ = ["GRAVITY_MPS2", "MEAS_NAMES", "AirDataEkf", "Noise", "StepOptions", "StepOutcome",
           "rotation_integrals", "skew3"]

#: Variance inflation of an excluded (faulty) measurement, reported in the innovation
#: covariance so monitors see how uncertain the estimate became.
EXCLUDED_R_GAIN = 1e4
#: Time constant of the running accelerometer-noise estimate [s].
ACCEL_NOISE_TAU_S = 2.0
#: The prefilter's cutoff is capped at this fraction of the step rate (0.4 fs keeps
#: the bilinear transform well-behaved).
MAX_CUTOFF_FRACTION = 0.4


def skew3(x: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """[x]x, the cross-product matrix: skew3(a) @ b == cross(a, b)."""
    return np.array(((0.0, -x[2], x[1]), (x[2], 0.0, -x[0]), (-x[1], x[0], 0.0)))


def rotation_integrals(
    gyro: tuple[float, float, float], dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Phi = exp(-[omega]x dt) and Gamma = int_0^dt exp(-[omega]x s) ds (Rodrigues).

    With K = [omega]x, K^2 = omega omega^T - |omega|^2 I, so
    Phi   = I - a K + b K^2,   a = sin(th)/|w|,  b = (1 - cos th)/|w|^2,
    Gamma = dt I - b K + c K^2, c = (dt - sin(th)/|w|)/|w|^2,   th = |w| dt;
    for small th the Taylor series of a, b, c are used (what ``predict`` computes).
    """
    wx, wy, wz = (float(g) for g in gyro)
    a, b, c, wn2 = rodrigues_coefficients(wx, wy, wz, dt)
    phi, gam = np.empty((3, 3)), np.empty((3, 3))
    ikk2(phi, 1.0, a, b, wx, wy, wz, wn2)
    ikk2(gam, dt, b, c, wx, wy, wz, wn2)
    return phi, gam


@dataclass(frozen=True, slots=True)
class Noise:
    """Covariances, already as numpy diagonals (see settings.profile.NoiseSection)."""

    q_accel: np.ndarray
    q_gyro: np.ndarray
    q_wind: np.ndarray
    r_gnss: np.ndarray
    r_accel_model: np.ndarray
    r_sideslip: float | None
    reference_rate_hz: float
    #: model-bias random-walk density per body axis [(m/s^2)^2/s] (``bias_axes`` only)
    q_model_bias: np.ndarray | None = None
    #: gust standard deviation sigma_g [m/s] and length scale L_g [m] of the gust
    #: states (``gust_axes`` only), and the least speed V_min [m/s] of their decay
    gust_sigma_mps: float = 0.0
    gust_length_m: float = 200.0
    gust_min_speed_mps: float = 1.0


@dataclass(frozen=True, slots=True)
class StepOptions:
    """What a step does besides the noise (settings.profile.FilterSection)."""

    #: zero-sideslip variance [(m/s)^2] (None: no pseudo-measurement), fused only
    #: while the prior airspeed is at least ``sideslip_min_airspeed_mps`` (wing-borne)
    r_sideslip: float | None = None
    sideslip_min_airspeed_mps: float = 0.0
    #: the GNSS outlier gate: max(gate_min, gate_sigma sqrt(tr S)) [m/s]
    gnss_gate_min_mps: float = 5.0
    gnss_gate_sigma: float = 5.0
    #: a fix older than this [s] is carried forward by at most this much
    staleness_s: float = 0.5
    prefilter_hz: float | None = 5.0
    adaptive_accel_noise: bool = False
    #: the zero-vertical-wind prior's variance [(m/s)^2] (None: none)
    r_vertical_wind: float | None = None
    #: Eq. 38 on the a_z row (and the vertical-wind prior handing over to it)
    az_schedule: bool = False


@dataclass(slots=True)
class StepOutcome:
    """What one step fused and reported, and the outputs (``ekf_step`` layout)."""

    #: the fused measurement names, in fusion order
    fused: tuple[str, ...]
    #: name -> (innovation, innovation variance), fused first then reported-only
    diag: dict[str, tuple[float, float]]
    gnss_gated: bool
    #: [|v|, sigma, finite, u, v, w, mu_n, mu_e, mu_d, P_mu diagonal (3)]
    outputs: list[float]
    alpha_deg: float
    beta_deg: float


class AirDataEkf:
    """The EKF: x and P (6 states, plus one model-bias state per axis in ``bias_axes``,
    body axes 0-2, then with ``gust_axes`` (0, 1) the north and east gust states), the
    constants of its step and the step's own state (prefilter, vibration noise)."""

    __slots__ = ("x", "P", "_noise", "bias_axes", "gust_axes", "n", "model", "options",
                 "consts", "fs", "_fm_prm", "_inp", "_res")

    def __init__(self, noise: Noise, bias_axes: tuple[int, ...] = (),
                 gust_axes: tuple[int, ...] = (), *, model: ForceModel | None = None,
                 options: StepOptions | None = None):
        if len(bias_axes) > MAX_BIAS_STATES or any(a not in (0, 1, 2) for a in bias_axes):
            raise ValueError(f"bias_axes must be up to 3 body axes 0-2, not {bias_axes}")
        if tuple(gust_axes) not in ((), (0, 1)):
            raise ValueError(f"gust_axes must be () or the horizontal (0, 1), not {gust_axes}")
        #: body axis of each model-bias state x[6 + k] (0 x, 1 y, 2 z)
        self.bias_axes = tuple(int(a) for a in bias_axes)
        #: NED axis of each gust state x[6 + len(bias_axes) + k] (0 n, 1 e): () or (0, 1)
        self.gust_axes = tuple(int(a) for a in gust_axes)
        #: state dimension
        self.n = 6 + len(self.bias_axes) + len(self.gust_axes)
        self.model = model
        self.options = options if options is not None else StepOptions()
        self.fs = np.zeros(E.FS_SIZE)
        self._fm_prm = pack_params(model) if model is not None else np.zeros(N_PARAMS)
        self._inp = np.zeros(E.N_INP)
        self._res = np.zeros(E.RESULT_SIZE)
        self.noise = noise
        self.x = np.zeros(self.n)
        self.P = np.eye(self.n)

    def bias_state(self, axis: int) -> int:
        """Index in x of the model-bias state of body axis ``axis``, or -1."""
        return 6 + self.bias_axes.index(axis) if axis in self.bias_axes else -1

    def gust_state(self, axis: int) -> int:
        """Index in x of the gust state of NED axis ``axis``, or -1."""
        if axis not in self.gust_axes:
            return -1
        return 6 + len(self.bias_axes) + self.gust_axes.index(axis)

    @property
    def noise(self) -> Noise:
        return self._noise

    @noise.setter
    def noise(self, noise: Noise) -> None:
        qb = noise.q_model_bias
        if self.bias_axes and qb is None:
            raise ValueError("a filter with model-bias states needs noise.q_model_bias")
        if self.gust_axes and not (noise.gust_sigma_mps > 0.0 and noise.gust_length_m > 0.0):
            raise ValueError("a filter with gust states needs noise.gust_sigma_mps and "
                             "gust_length_m > 0")
        self._noise = noise
        self.consts = self._constants()

    def _constants(self) -> np.ndarray:
        """``ekf_step.CONSTS`` of this filter."""
        n, o, m = self._noise, self.options, self.model
        axes = m.axes if m is not None else (False, False, False)
        qbs = [float(n.q_model_bias[a]) for a in self.bias_axes]
        gust = ((float(len(self.gust_axes)), 1.0 / float(n.gust_length_m),
                 float(n.gust_sigma_mps) ** 2, float(n.gust_min_speed_mps))
                if self.gust_axes else (0.0, 0.0, 0.0, 1.0))
        if o.r_vertical_wind is None:
            vw_mode = 0.0
        elif m is None or not axes[2]:
            vw_mode = 1.0  # only the prior separates w from mu_d
        else:
            vw_mode = 2.0 if o.az_schedule else 0.0  # a_z alone separates them
        c = np.array((
            *(float(r) for r in n.r_gnss), o.gnss_gate_min_mps, o.gnss_gate_sigma,
            *(float(r) for r in n.r_accel_model), *(1.0 if a else 0.0 for a in axes),
            -1.0 if o.r_sideslip is None else o.r_sideslip, EXCLUDED_R_GAIN,
            *(float(q) for q in n.q_accel), *(float(q) for q in n.q_gyro),
            *(float(q) for q in n.q_wind), float(n.reference_rate_hz),
            float(n.reference_rate_hz), ACCEL_NOISE_TAU_S,
            *(float(self.bias_state(i)) for i in range(3)),
            *(qbs + [0.0] * (MAX_BIAS_STATES - len(qbs))),
            *(float(self.gust_state(i)) for i in range(3)), *gust,
            -1.0 if o.prefilter_hz is None else o.prefilter_hz, MAX_CUTOFF_FRACTION,
            1.0 if o.adaptive_accel_noise else 0.0,
            vw_mode, o.r_vertical_wind or 0.0,
            1.0 if o.az_schedule and m is not None else 0.0), dtype=float)
        assert len(c) == N_CONSTS
        return c

    # -- initial conditions (paper V.C) -------------------------------------------
    def initialise(self, vel_body_mps: np.ndarray, p0_velocity: float, wind_var: np.ndarray,
                   bias_var: float = 0.0) -> None:
        """Body velocity as given (zero in the paper), wind zero; P0 identity-like with
        the wind variances set to their process noise value (paper V.C). Model biases
        zero with variance ``bias_var`` [(m/s^2)^2]; gusts zero with their stationary
        variance sigma_g^2. The prefilter primes again on the next step."""
        self.x = np.zeros(self.n)
        self.x[:3] = vel_body_mps
        gust_var = self.consts[E.C_GUST + 2]
        self.P = np.diag(np.concatenate((np.full(3, p0_velocity), wind_var,
                                         np.full(len(self.bias_axes), bias_var),
                                         np.full(len(self.gust_axes), gust_var))))
        self.fs[E.FS_PRIMED] = 0.0

    def reprime_prefilter(self) -> None:
        """An input changed source (a failed RPM or skew taken from its command): the
        prefilter starts again at steady state on the next step's inputs, instead of
        ramping from the failed readings over its time constant."""
        self.fs[E.FS_PRIMED] = 0.0

    # -- one step ----------------------------------------------------------------------
    def step(self, dt: float, wind_q_gain: float, raw: tuple[float, ...], r_eb: Mat3,
             vel: tuple[float, float, float, float | None, float] | None, *,
             do_model: bool, exclude_bits: int, prior_allowed: bool) -> StepOutcome | None:
        """One step (``ekf_step``): ``raw`` the accel, gyro, pusher and hover RPM and
        skew before the prefilter; ``vel`` a GNSS fix (vn, ve, vd, accuracy or None,
        age [s]) or None; ``do_model`` the model's inputs are all there;
        ``exclude_bits`` bit k leaves out MEAS_NAMES[k]; ``prior_allowed`` False on the
        step that starts the filter. None if the update was numerically singular."""
        o = self.options
        x = self.x
        sideslip_on = True
        if o.sideslip_min_airspeed_mps > 0.0:  # wing-borne as of the step's prior
            u, v, w = x[0], x[1], x[2]
            sideslip_on = u * u + v * v + w * w >= o.sideslip_min_airspeed_mps ** 2
        if vel is None:
            fix = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        else:
            acc = vel[3]
            have_acc = acc is not None and acc > 0
            fix = (1.0, vel[0], vel[1], vel[2], 1.0 if have_acc else 0.0,
                   float(acc**2) if have_acc else 0.0,
                   max(0.0, min(vel[4], o.staleness_s)))
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r_eb
        inp = self._inp
        inp[:] = (dt, wind_q_gain, *raw, r00, r01, r02, r10, r11, r12, r20, r21, r22, *fix,
                  1.0 if do_model and self.model is not None else 0.0, exclude_bits,
                  1.0 if sideslip_on else 0.0, 1.0 if prior_allowed else 0.0)
        res = self._res
        step_kernel(x, self.P, self.consts, self.fs, self._fm_prm, inp, res)
        out = res.tolist()
        if out[0] != 0.0:
            return None
        nf, ne = int(out[2]), int(out[3])
        diag: dict[str, tuple[float, float]] = {}
        names = []
        k = 4
        for _ in range(nf):
            nm = MEAS_NAMES[int(out[k])]
            diag[nm] = (out[k + 1], out[k + 2])
            names.append(nm)
            k += 3
        for _ in range(ne):
            diag[MEAS_NAMES[int(out[k])]] = (out[k + 1], out[k + 2])
            k += 3
        return StepOutcome(tuple(names), diag, out[1] != 0.0,
                           out[E.OUTPUTS_AT:E.ALPHA_AT], out[E.ALPHA_AT], out[E.ALPHA_AT + 1])

    def restart_velocity(self, vel_ned_mps, r_eb: np.ndarray, p0_velocity: float) -> None:
        """Restart the air velocity from a GNSS fix through the wind held (mean plus
        any gust): v = R_Eb^T (V - wind), its correlation with the rest forgotten and
        its variance ``p0_velocity``. A NaN vertical fix takes R_Eb v + wind's."""
        x, P = self.x, self.P
        wind = x[3:6].copy()
        for j in self.gust_axes:
            wind[j] += x[self.gust_state(j)]
        vn = np.array(vel_ned_mps, dtype=float)
        if not np.isfinite(vn[2]):
            vn[2] = float(r_eb[2] @ x[:3] + wind[2])
        x[:3] = r_eb.T @ (vn - wind)
        P[:3, 3:] = 0.0
        P[3:, :3] = 0.0
        P[:3, :3] = np.eye(3) * p0_velocity

    # -- the parts on their own (tests, tools) -------------------------------------------
    def restore_wind(self, wind_ned_mps, vel_ned_mps, r_eb: np.ndarray,
                     p0_velocity: float) -> None:
        """Set the wind to one held earlier (the mean; any gust states to 0), then
        restart the air velocity from the fix through it (:meth:`restart_velocity`)."""
        self.x[3:6] = wind_ned_mps
        for j in self.gust_axes:
            self.x[self.gust_state(j)] = 0.0
        self.restart_velocity(vel_ned_mps, r_eb, p0_velocity)

    def predict(self, dt: float, accel, gyro, r_eb, wind_q_gain: float = 1.0) -> None:
        """Eq. 3-4 over dt [s] alone (no prefilter, no vibration noise): ``accel``,
        ``gyro`` FRD vectors, ``r_eb`` R_Eb (3x3)."""
        c = self.consts
        kw = dt * wind_q_gain
        r = np.asarray(r_eb, dtype=float)
        prm = np.empty(PREDICT_PARAMS)
        prm[:23] = (dt, *accel, *gyro, *r[2], *c[E.C_QA:E.C_QA + 3], *c[E.C_QG:E.C_QG + 3],
                    dt * c[E.C_EKF_HZ], *(c[E.C_QW:E.C_QW + 3] * kw),
                    *(c[E.C_QB:E.C_QB + 3] * dt))
        prm[GUST_AT:GUST_AT + 4] = c[E.C_GUST:E.C_GUST + 4]
        prm[GUST_AT + 4:] = r[:2].ravel()
        predict_kernel(self.x, self.P, prm)

    def update(self, h_rows: np.ndarray, innov: np.ndarray, r_diag: np.ndarray) -> np.ndarray:
        """Fuse m measurements at once (Eq. 53-57, Joseph form); diag(S)."""
        s_diag = np.empty(len(r_diag))
        if update_kernel(self.x, self.P, np.asarray(h_rows, dtype=float),
                         np.asarray(innov, dtype=float), np.asarray(r_diag, dtype=float),
                         s_diag) != 0:
            raise np.linalg.LinAlgError("singular innovation covariance")
        return s_diag

    # -- outputs ----------------------------------------------------------------------------
    def outputs(self) -> list[float]:
        """[|v|, sigma_|v|, finite (1.0/0.0), x (6), P_mu diagonal (3)] in one call."""
        out = np.empty(12)
        outputs_kernel(self.x, self.P, out)
        return out.tolist()

    def airspeed(self) -> tuple[float, float]:
        """True airspeed |v| [m/s] and its first-order 1-sigma sqrt(g^T P_vv g),
        g = v / |v| (trace/3 at rest)."""
        out = self.outputs()
        return out[0], out[1]

    def is_finite(self) -> bool:
        return bool(all_finite_kernel(self.x, self.P))

    def gust(self) -> tuple[float, ...]:
        """The gust states [m/s], in ``gust_axes`` order (empty without)."""
        return tuple(self.x[6 + len(self.bias_axes):].tolist())

    def model_bias(self) -> tuple[float, ...]:
        """The model-bias states [m/s^2], in ``bias_axes`` order (empty without)."""
        return tuple(self.x[6:6 + len(self.bias_axes)].tolist())
