"""The synthetic air data EKF (paper Section V and Appendix B, Eq. 42-57).

State  x = [u, v, w, mu_n, mu_e, mu_d]  (body FRD air velocity [m/s], NED wind [m/s])
Inputs   accelerometer a (specific force, FRD) [m/s^2], gyro omega [rad/s], attitude
         R_Eb, and the force model's actuator inputs.
Measurements (any subset per step)
  * GNSS NED velocity, Eq. 2:  V^E = R_Eb [u v w]^T + mu
  * model specific force, Eq. 30-32:  a_m = F(u, v, w, inputs) / m, per body axis
  * zero sideslip pseudo-measurement (kinematic variant):  v = 0

Prediction, Eq. 3-4 with constant omega and b = R_bE g + a over the step, solved
exactly rather than by the Euler step of Eq. 51:

  v(t + dt) = exp(-[omega]x dt) v(t) + Gamma b,   Gamma = int_0^dt exp(-[omega]x s) ds
  mu(t + dt) = mu(t)

so the state transition Jacobian F = blockdiag(exp(-[omega]x dt), I) is exact.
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


class AirDataEkf:
    """6-state EKF. Owns only x and P; the pipeline decides what to fuse."""

    __slots__ = ("x", "P", "_noise", "_qa_diag", "_qg_diag", "_qw_diag", "_ref_hz",
                 "accel_var_floor")

    def __init__(self, noise: Noise):
        self.noise = noise
        #: per-axis lower bound on the accelerometer variance (adaptive, see pipeline)
        self.accel_var_floor: np.ndarray | tuple[float, float, float] | None = None
        self.x = np.zeros(6)
        self.P = np.eye(6)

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
        self._ref_hz = float(noise.reference_rate_hz)

    # -- initial conditions (paper V.C) -------------------------------------------
    def initialise(self, vel_body_mps: np.ndarray, p0_velocity: float, wind_var: np.ndarray):
        """Body velocity as given (zero in the paper), wind zero; P0 identity-like with
        the wind variances set to their process noise value (paper V.C)."""
        self.x = np.zeros(6)
        self.x[:3] = vel_body_mps
        self.P = np.diag(np.concatenate((np.full(3, p0_velocity), wind_var)))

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
        3x3 array or nested sequence (only its third row, R_bE's gravity column, is
        read). Q_v = Q_a + [v]x Q_g [v]x^T for diagonal Q_g (Eq. 36, 48), Q_mu = q_wind dt.
        """
        a1, a2, a3 = self._qa_diag
        fl = self.accel_var_floor
        if fl is not None:
            a1, a2, a3 = max(a1, fl[0]), max(a2, fl[1]), max(a3, fl[2])
        g1, g2, g3 = self._qg_diag
        qw1, qw2, qw3 = self._qw_diag
        kw = dt * wind_q_gain
        r2 = r_eb[2]
        prm = np.array((
            dt, accel[0], accel[1], accel[2], gyro[0], gyro[1], gyro[2], r2[0], r2[1], r2[2],
            a1, a2, a3, g1, g2, g3, dt * self._ref_hz, qw1 * kw, qw2 * kw, qw3 * kw,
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
        """:meth:`update` with H, y and R diagonal packed as one m x 8 array [H | y | r]."""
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
        """Eq. 2: predicted NED ground velocity and its 3x6 Jacobian [R_Eb, I]."""
        h = r_eb @ self.x[:3] + self.x[3:]
        return h, np.hstack((r_eb, np.eye(3)))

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
