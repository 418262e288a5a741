"""The synthetic air data EKF (paper Section V and Appendix B, Eq. 42-57).

State  x = [u, v, w, mu_n, mu_e, mu_d]  (body FRD air velocity [m/s], NED wind [m/s]),
       optionally followed by model-bias states b_i [m/s^2], one per body axis i listed
       in ``bias_axes`` (opt-in per profile, ``NoiseSection.q_model_bias``), then
       optionally by north and east gust states g_n, g_e [m/s] (``gust_axes`` (0, 1),
       opt-in, ``NoiseSection.gust_sigma_mps``): the wind is then mu + (g_n, g_e, 0),
       a slowly varying mean plus a Gauss-Markov gust
Inputs   accelerometer a (specific force, FRD) [m/s^2], gyro omega [rad/s], attitude
         R_Eb, and the force model's actuator inputs.
Measurements (any subset per step)
  * GNSS NED velocity, Eq. 2:  V^E = R_Eb [u v w]^T + mu  (+ g_j on a gust axis j)
  * model specific force, Eq. 30-32:  a_m = F(u, v, w, inputs) / m, per body axis;
    with a bias state on axis i:  a_i = F_i(u, v, w, inputs) / m + g(Lambda) b_i,
    g = sin^2(Lambda) (``pipeline.model_bias_gain``; Lambda the wing skew)
  * zero sideslip pseudo-measurement (kinematic variant):  v = 0

Prediction, Eq. 3-4 with constant omega and b = R_bE g + a over the step, solved
exactly rather than by the Euler step of Eq. 51:

  v(t + dt) = exp(-[omega]x dt) v(t) + Gamma b,   Gamma = int_0^dt exp(-[omega]x s) ds
  mu(t + dt) = mu(t)
  b_i(t + dt) = b_i(t)      (random walk: E[(b_i(t + dt) - b_i(t))^2] = q_b,i dt)
  with gust states g = (g_n, g_e): the wind is mu + E g (E = [e_n e_e]), and

  g(t + dt) = phi_g g(t) + n,   phi_g = exp(-V dt / L_g),   E[n n^T] = q_g I,
                                q_g = sigma_g^2 (1 - phi_g^2)
  v(t + dt) = ... + (1 - phi_g) C g(t) - C n,   C = R_Eb^T E

so the state transition Jacobian F = blockdiag(exp(-[omega]x dt), I) is exact without
gust states. With them F has the rows v: [Phi - (C g) (d phi_g/dv)^T, 0, 0, (1 - phi_g) C]
and g: [g (d phi_g/dv)^T, 0, 0, phi_g I] (d phi_g / dv = -phi_g dt v / (L_g |v|),
zero where V = max(|v|, V_min) is floored) and Q the noise n on g and -C n on v.

The gust states (opt-in, ``NoiseSection.gust_sigma_mps``). The wind random walk
q_wind is sized for a mean wind that drifts over minutes. Dryden turbulence (Wenz &
Johansen Eq. 11-15, MIL-F-8785C low altitude) is a first-order Gauss-Markov process
per axis with standard deviation sigma_g (about 2.2 m/s horizontally in moderate
turbulence at 50 m) and correlation time L_g / V (L_g = 200 m: 10 s at 20 m/s), and
the discrete form above is exact for any step. As a random walk that is
2 sigma_g^2 / tau = 1 (m/s)^2/s, four orders above q_wind. A gust changes the air
velocity, not the ground velocity: the accelerometer does not see it, only the
force model does. Hence the coupling: when the gust decays or is driven, the air
velocity takes the opposite change, and R_Eb v + mu + E g, what GNSS measures, is
left as the accelerometer integrated it. With only the slow wind the force model's
view of each gust moves the air velocity and, with it, the ground velocity between
fixes (on a simulated moderate-turbulence VSQP flight with the true model the
6-state filter's horizontal GNSS innovations have 1.4-2.3 m/s standard deviation and
0.6-0.9 m/s mean; with the gust states 0.09 m/s, the calm-air value). There is no
vertical gust state: the vertical-wind prior (``NoiseSection.r_vertical_wind``) stands
for vertical gusts, and a vertical wind random walk fast enough for them
(q_wind_d = 0.04 (m/s)^2/s) left the simulated VSQP airspeed error as it was.

The model-bias states (opt-in, off in every shipped profile). The force model's
coefficients are identified on one airframe and flight; on another they are wrong by
some percent, and a coefficient error is a specific-force error: with the VSQP's
coefficients perturbed +-15 % the pusher's K1 RPM^2 term alone is off by up to 5 N at
cruise (0.7 m/s^2 on a_x), which the filter, trusting a_x = F_x(u)/m, turns into an
airspeed error of that over |dF_x/du|/m = 0.35 1/s. b_i carries that error as a slowly
varying offset of the model. It is observable only through the kinematics: GNSS
velocity V = R_Eb v + mu over changes of heading (turns) separates the air velocity
from a slowly varying wind, and then a_i - F_i(v)/m is g b_i; in straight flight
(v, mu, b) share one unobserved direction. That holds while the wind is what the
random walk says it is. In turbulence it is not: a gust is a change of mu that only
the model sees, and a bias absorbs gusts the way the wind state would. On simulated
VSQP flights (``vsqp-transition``, +-15 % coefficients, q_b = 1e-6 (m/s^2)^2/s on
a_x) it cuts the forward-flight RMS error of the worst seeds from 2.0 to 0.3 m/s
without turbulence and from 1.7-2.1 to 0.6-0.7 m/s in light Dryden turbulence (a seed
whose model was nearly right gets worse, 0.45 to 0.8 m/s), but makes every seed
worse in moderate turbulence (sigma_u 2.2 m/s, L_u 200 m): there the gusts alone put
an ideal batch fit of a constant airspeed offset over a whole forward-flight phase
off by about 0.75 m/s RMS (up to 1.35 m/s), and the filter's bias wanders further.
With the gust states as well it is worse still (forward 3.6-5.7 m/s over seeds 1-12;
even with the true model, seed 2, the bias leaves zero in the transition, where the
a_z innovation reaches 4.8 m/s^2 as the skew passes 60-76 deg, and the gusts, which
share its along-track direction in straight flight, then hold it there).

Process noise (Eq. 36, Eq. 48): accelerometer noise enters v directly; gyro noise
enters as v x w_omega, i.e. L_omega = [v]x. The update uses the Joseph form
P = (I - KH) P (I - KH)^T + K R K^T, then symmetrises (the public C++ port's plain
(I - KH)P is one of the defects listed in vsqp_model.md).

The per-step algebra runs in the compiled kernels of ``ekf_kernels`` (numba) when
numba is installed, else in their numpy equivalents: the same numbers either way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from synthair_companion.core.ekf_kernels import (
    GRAVITY_MPS2,
    MAX_BIAS_STATES,
    all_finite,
    outputs_kernel,
    predict_kernel,
    quad_forms,
    rodrigues_coefficients,
    update_kernel,
    update_packed_kernel,
)

__all__ = ["GRAVITY_MPS2", "AirDataEkf", "Noise", "rotation_integrals", "skew3"]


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
    for small th the Taylor series of a, b, c are used.
    """
    wx, wy, wz = gyro
    a, b, c, wn2 = rodrigues_coefficients(wx, wy, wz, dt)
    return _i_k_k2(1.0, a, b, wx, wy, wz, wn2), _i_k_k2(dt, b, c, wx, wy, wz, wn2)


def _i_k_k2(d, a, b, wx, wy, wz, wn2) -> np.ndarray:
    """d I - a K + b K^2 for K = [w]x."""
    e = d - b * wn2
    return np.array((
        (e + b * wx * wx, a * wz + b * wx * wy, -a * wy + b * wx * wz),
        (-a * wz + b * wy * wx, e + b * wy * wy, a * wx + b * wy * wz),
        (a * wy + b * wz * wx, -a * wx + b * wz * wy, e + b * wz * wz),
    ))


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


class AirDataEkf:
    """6-state EKF (plus one model-bias state per axis in ``bias_axes``, body axis
    indices 0-2 for x, y, z, in state order after the wind, then with ``gust_axes``
    (0, 1) the north and east gust states). Owns only x and P; the pipeline
    decides what to fuse."""

    __slots__ = ("x", "P", "_noise", "_qa_diag", "_qg_diag", "_qw_diag", "_qb_diag",
                 "_gust_prm", "_ref_hz", "accel_var_floor", "bias_axes", "gust_axes", "n")

    def __init__(self, noise: Noise, bias_axes: tuple[int, ...] = (),
                 gust_axes: tuple[int, ...] = ()):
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
        self.noise = noise
        #: per-axis lower bound on the accelerometer variance (adaptive, see pipeline)
        self.accel_var_floor: np.ndarray | tuple[float, float, float] | None = None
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
        # the diagonals as floats, once (the prediction reads them every step)
        self._noise = noise
        self._qa_diag = tuple(float(q) for q in noise.q_accel)
        self._qg_diag = tuple(float(q) for q in noise.q_gyro)
        self._qw_diag = tuple(float(q) for q in noise.q_wind)
        qb = noise.q_model_bias
        if self.bias_axes and qb is None:
            raise ValueError("a filter with model-bias states needs noise.q_model_bias")
        # per bias state, padded with zeros to MAX_BIAS_STATES (predict's layout)
        qbs = [float(qb[a]) for a in self.bias_axes]
        self._qb_diag = tuple(qbs + [0.0] * (MAX_BIAS_STATES - len(qbs)))
        if self.gust_axes and not (noise.gust_sigma_mps > 0.0 and noise.gust_length_m > 0.0):
            raise ValueError("a filter with gust states needs noise.gust_sigma_mps and "
                             "gust_length_m > 0")
        # ekf_kernels.PREDICT_PARAMS from GUST_AT: n_g, 1 / L_g, sigma_g^2, V_min
        self._gust_prm = ((float(len(self.gust_axes)), 1.0 / float(noise.gust_length_m),
                           float(noise.gust_sigma_mps) ** 2, float(noise.gust_min_speed_mps))
                          if self.gust_axes else (0.0, 0.0, 0.0, 1.0))
        self._ref_hz = float(noise.reference_rate_hz)

    # -- initial conditions (paper V.C) -------------------------------------------
    def initialise(self, vel_body_mps: np.ndarray, p0_velocity: float, wind_var: np.ndarray,
                   bias_var: float = 0.0):
        """Body velocity as given (zero in the paper), wind zero; P0 identity-like with
        the wind variances set to their process noise value (paper V.C). Model biases
        zero with variance ``bias_var`` [(m/s^2)^2]; gusts zero with their stationary
        variance sigma_g^2."""
        self.x = np.zeros(self.n)
        self.x[:3] = vel_body_mps
        self.P = np.diag(np.concatenate((np.full(3, p0_velocity), wind_var,
                                         np.full(len(self.bias_axes), bias_var),
                                         np.full(len(self.gust_axes), self._gust_prm[2]))))

    # -- prediction ------------------------------------------------------------------
    def predict(
        self,
        dt: float,
        accel: np.ndarray,
        gyro: tuple[float, float, float],
        r_eb: np.ndarray,
        wind_q_gain: float = 1.0,
    ) -> None:
        """Eq. 3-4 over dt [s]; Eq. 52 with F exact and Q scaled with dt.

        ``accel``, ``gyro``: FRD vectors (any sequence of 3 floats); ``r_eb``: R_Eb as a
        3x3 array or nested sequence (its third row is R_bE's gravity column; the first
        two are read by the gust model only). Q_v = Q_a + [v]x Q_g [v]x^T for diagonal
        Q_g (Eq. 36, 48), Q_mu = q_wind dt, Q_b = q_model_bias dt (the model-bias random
        walk, not scaled by ``wind_q_gain``), and the gust model's Q (module docstring;
        not scaled either).
        """
        a1, a2, a3 = self._qa_diag
        fl = self.accel_var_floor
        if fl is not None:
            a1, a2, a3 = max(a1, fl[0]), max(a2, fl[1]), max(a3, fl[2])
        g1, g2, g3 = self._qg_diag
        qw1, qw2, qw3 = self._qw_diag
        qb1, qb2, qb3 = self._qb_diag
        kw = dt * wind_q_gain
        r2 = r_eb[2]
        prm = np.array((
            dt, accel[0], accel[1], accel[2], gyro[0], gyro[1], gyro[2], r2[0], r2[1], r2[2],
            a1, a2, a3, g1, g2, g3, dt * self._ref_hz, qw1 * kw, qw2 * kw, qw3 * kw,
            qb1 * dt, qb2 * dt, qb3 * dt, *self._gust_prm, *r_eb[0], *r_eb[1],
        ), dtype=float)
        predict_kernel(self.x, self.P, prm)

    # -- update ------------------------------------------------------------------------
    def update(self, h_rows: np.ndarray, innov: np.ndarray, r_diag: np.ndarray) -> np.ndarray:
        """Fuse m measurements at once (Eq. 53-57, Joseph form). Returns the diagonal of
        the innovation covariance S (for normalised-innovation monitors)."""
        s_diag = np.empty(len(r_diag))
        if update_kernel(self.x, self.P, h_rows, innov, r_diag, s_diag) != 0:
            raise np.linalg.LinAlgError("singular innovation covariance")
        return s_diag

    def update_packed(self, hyr: np.ndarray) -> np.ndarray:
        """:meth:`update` with H, y and R diagonal packed as one m x (n + 2) array
        [H | y | r]."""
        s_diag = np.empty(len(hyr))
        if update_packed_kernel(self.x, self.P, hyr, s_diag) != 0:
            raise np.linalg.LinAlgError("singular innovation covariance")
        return s_diag

    def innovation_variance(self, h_rows: np.ndarray, r_diag: np.ndarray) -> np.ndarray:
        """diag(H P H^T + R) without updating (for gated-out measurements)."""
        out = np.empty(len(h_rows))
        quad_forms(self.P, h_rows, out)
        return out + r_diag

    # -- measurement models --------------------------------------------------------------
    def gnss_model(self, r_eb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 2: predicted NED ground velocity R_Eb v + mu (+ g on the gust axes) and
        its 3 x n Jacobian [R_Eb, I, 0, E_g] (E_g: 1 where a row's axis has a gust)."""
        h = r_eb @ self.x[:3] + self.x[3:6]
        jac = np.hstack((r_eb, np.eye(3), np.zeros((3, self.n - 6))))
        for j in self.gust_axes:
            k = self.gust_state(j)
            h[j] += self.x[k]
            jac[j, k] = 1.0
        return h, jac

    def gust(self) -> tuple[float, ...]:
        """The gust states [m/s], in ``gust_axes`` order (empty without)."""
        k = 6 + len(self.bias_axes)
        return tuple(self.x[k:].tolist())

    def model_bias(self) -> tuple[float, ...]:
        """The model-bias states [m/s^2], in ``bias_axes`` order (empty without)."""
        return tuple(self.x[6:6 + len(self.bias_axes)].tolist())

    # -- outputs ----------------------------------------------------------------------------
    def airspeed(self) -> tuple[float, float]:
        """True airspeed |v| [m/s] and its 1-sigma from P (first-order)."""
        return airspeed_of(self.x, self.P)

    def outputs(self) -> list[float]:
        """[|v|, sigma_|v|, finite (1.0/0.0), x (6), P_mu diagonal (3)] in one call."""
        out = np.empty(12)
        outputs_kernel(self.x, self.P, out)
        return out.tolist()

    def is_finite(self) -> bool:
        return bool(all_finite(self.x, self.P))


def airspeed_of(x: np.ndarray, P: np.ndarray) -> tuple[float, float]:
    """|v| and its first-order 1-sigma sqrt(g^T P_vv g), g = v / |v| (trace/3 at rest)."""
    u, v, w = x[:3].tolist()
    va = math.sqrt(u * u + v * v + w * w)
    p = P[:3, :3].tolist()
    if va < 1e-3:
        return va, math.sqrt(max((p[0][0] + p[1][1] + p[2][2]) / 3.0, 0.0))
    g0, g1, g2 = u / va, v / va, w / va
    var = ((g0 * p[0][0] + g1 * p[1][0] + g2 * p[2][0]) * g0
           + (g0 * p[0][1] + g1 * p[1][1] + g2 * p[2][1]) * g1
           + (g0 * p[0][2] + g1 * p[1][2] + g2 * p[2][2]) * g2)
    return va, math.sqrt(max(var, 0.0))
