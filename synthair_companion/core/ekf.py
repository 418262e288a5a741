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

GRAVITY_MPS2 = 9.80665
_I6 = np.eye(6)


def skew3(x: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """[x]x, the cross-product matrix: skew3(a) @ b == cross(a, b)."""
    return np.array(((0.0, -x[2], x[1]), (x[2], 0.0, -x[0]), (-x[1], x[0], 0.0)))


def rotation_integrals(
    gyro: tuple[float, float, float], dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Phi = exp(-[omega]x dt) and Gamma = int_0^dt exp(-[omega]x s) ds (Rodrigues)."""
    k = skew3(gyro)
    k2 = k @ k
    wn2 = gyro[0] ** 2 + gyro[1] ** 2 + gyro[2] ** 2
    th2 = wn2 * dt * dt
    if th2 < 1e-8:
        # series to third order: exp(-K dt) = I - K dt + K^2 dt^2/2, Gamma likewise
        phi = np.eye(3) - k * dt + k2 * (0.5 * dt * dt)
        gam = np.eye(3) * dt - k * (0.5 * dt * dt) + k2 * (dt**3 / 6.0)
        return phi, gam
    wn = math.sqrt(wn2)
    th = wn * dt
    s, c = math.sin(th), math.cos(th)
    phi = np.eye(3) - k * (s / wn) + k2 * ((1.0 - c) / wn2)
    gam = np.eye(3) * dt - k * ((1.0 - c) / wn2) + k2 * ((dt - s / wn) / wn2)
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


class AirDataEkf:
    """6-state EKF. Owns only x and P; the pipeline decides what to fuse."""

    __slots__ = ("x", "P", "noise", "_qa", "_qg")

    def __init__(self, noise: Noise):
        self.noise = noise
        self._qa = np.diag(noise.q_accel)
        self._qg = np.diag(noise.q_gyro)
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
        v = x[:3]
        # R_bE [0 0 g]^T is g times the third row of R_Eb.
        b = accel + GRAVITY_MPS2 * r_eb[2]
        x[:3] = phi @ v + gam @ b
        vx = skew3(v)
        step_scale = dt * self.noise.reference_rate_hz
        qv = (self._qa + vx @ self._qg @ vx.T) * step_scale
        P = self.P
        pvv = phi @ P[:3, :3] @ phi.T + qv
        pvw = phi @ P[:3, 3:]
        P[:3, :3] = pvv
        P[:3, 3:] = pvw
        P[3:, :3] = pvw.T
        P[3, 3] += self.noise.q_wind[0] * dt * wind_q_gain
        P[4, 4] += self.noise.q_wind[1] * dt * wind_q_gain
        P[5, 5] += self.noise.q_wind[2] * dt * wind_q_gain

    # -- update ------------------------------------------------------------------------
    def update(self, h_rows: np.ndarray, innov: np.ndarray, r_diag: np.ndarray) -> np.ndarray:
        """Fuse m measurements at once (Eq. 53-57, Joseph form). Returns the diagonal of
        the innovation covariance S (for normalised-innovation monitors)."""
        P = self.P
        pht = P @ h_rows.T
        s = h_rows @ pht
        s[np.diag_indices_from(s)] += r_diag
        k = np.linalg.solve(s, pht.T).T
        self.x += k @ innov
        a = _I6 - k @ h_rows
        P = a @ P @ a.T + (k * r_diag) @ k.T
        self.P = 0.5 * (P + P.T)
        return np.diag(s).copy()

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
