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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgesv as _dgesv
from scipy.linalg.lapack import dposv as _dposv

GRAVITY_MPS2 = 9.80665
_I6 = np.eye(6)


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
    wn2 = wx * wx + wy * wy + wz * wz
    th2 = wn2 * dt * dt
    if th2 < 1e-6:
        a = dt * (1.0 - th2 / 6.0)
        b = dt * dt * (0.5 - th2 / 24.0)
        c = dt**3 * (1.0 / 6.0 - th2 / 120.0)
    else:
        wn = math.sqrt(wn2)
        th = wn * dt
        sn = math.sin(th)
        a = sn / wn
        b = (1.0 - math.cos(th)) / wn2
        c = (dt - sn / wn) / wn2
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

    __slots__ = ("x", "P", "noise", "_qa_diag", "_qg_diag", "_F", "accel_var_floor")

    def __init__(self, noise: Noise):
        self.noise = noise
        self._qa_diag = tuple(float(q) for q in noise.q_accel)
        self._qg_diag = tuple(float(q) for q in noise.q_gyro)
        self._F = np.eye(6)
        #: per-axis lower bound on the accelerometer variance (adaptive, see pipeline)
        self.accel_var_floor: np.ndarray | None = None
        self.x = np.zeros(6)
        self.P = np.eye(6)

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
        """Eq. 3-4 over dt [s]; Eq. 52 with F exact and Q scaled with dt."""
        phi, gam = rotation_integrals(gyro, dt)
        x = self.x
        # R_bE [0 0 g]^T is g times the third row of R_Eb.
        x[:3] = phi @ x[:3] + gam @ (accel + GRAVITY_MPS2 * r_eb[2])
        # Q_v = Q_a + [v]x Q_g [v]x^T, written out for diagonal Q_g (Eq. 36, 48)
        u, v, w = x[0], x[1], x[2]
        g1, g2, g3 = self._qg_diag
        a1, a2, a3 = self._qa_diag
        fl = self.accel_var_floor
        if fl is not None:
            a1, a2, a3 = max(a1, fl[0]), max(a2, fl[1]), max(a3, fl[2])
        sc = dt * self.noise.reference_rate_hz
        qw = self.noise.q_wind * (dt * wind_q_gain)
        f = self._F
        f[:3, :3] = phi
        P = f @ self.P @ f.T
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
        P[3, 3] += qw[0]
        P[4, 4] += qw[1]
        P[5, 5] += qw[2]
        self.P = P

    # -- update ------------------------------------------------------------------------
    def update(self, h_rows: np.ndarray, innov: np.ndarray, r_diag: np.ndarray) -> np.ndarray:
        """Fuse m measurements at once (Eq. 53-57, Joseph form). Returns the diagonal of
        the innovation covariance S (for normalised-innovation monitors)."""
        P = self.P
        pht = P @ h_rows.T
        s = h_rows @ pht
        m = len(r_diag)
        s.flat[:: m + 1] += r_diag
        s_diag = s.diagonal().copy()
        # K^T = S^-1 (P H^T)^T by Cholesky (S is SPD); LU if round-off broke that.
        _, kt, info = _dposv(s, pht.T)
        if info != 0:
            _, _, kt, info = _dgesv(s, pht.T)
            if info != 0:
                raise np.linalg.LinAlgError("singular innovation covariance")
        k = kt.T
        self.x += k @ innov
        a = _I6 - k @ h_rows
        P = a @ P @ a.T + (k * r_diag) @ kt
        self.P = 0.5 * (P + P.T)
        return s_diag

    def innovation_variance(self, h_rows: np.ndarray, r_diag: np.ndarray) -> np.ndarray:
        """diag(H P H^T + R) without updating (for gated-out measurements)."""
        return np.einsum("ij,jk,ik->i", h_rows, self.P, h_rows) + r_diag

    # -- measurement models --------------------------------------------------------------
    def gnss_model(self, r_eb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 2: predicted NED ground velocity and its 3x6 Jacobian [R_Eb, I]."""
        h = r_eb @ self.x[:3] + self.x[3:]
        return h, np.hstack((r_eb, np.eye(3)))

    # -- outputs ----------------------------------------------------------------------------
    def airspeed(self) -> tuple[float, float]:
        """True airspeed |v| [m/s] and its 1-sigma from P (first-order)."""
        v = self.x[:3]
        va = float(math.sqrt(v @ v))
        if va < 1e-3:
            return va, float(math.sqrt(max(np.trace(self.P[:3, :3]) / 3.0, 0.0)))
        g = v / va
        return va, float(math.sqrt(max(g @ self.P[:3, :3] @ g, 0.0)))

    def is_finite(self) -> bool:
        return bool(np.isfinite(self.x).all() and np.isfinite(self.P).all())
