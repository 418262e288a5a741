"""Exact-kinematics flights for estimator tests (no simulator, no noise unless asked).

Level flight at constant true airspeed V and angle of attack alpha, heading rate
psi_dot(t), coordinated turns (roll = atan(V psi_dot / g)), constant wind. Ground
velocity, body rates and specific force follow from the kinematics exactly:
    v_g = V (cos psi, sin psi, 0) + wind,   a_b = R_bE (dv_g/dt - g e_D).
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.core import samples as S
from synthair_companion.core.frames import dcm_body_to_ned

G = 9.80665


def _attitude(t, v_air, alpha, turn_amp, w):
    """Coordinated level turn with zero sideslip: body air velocity V(cos a, 0, sin a)
    stays horizontal when tan(theta) = tan(alpha) cos(phi)."""
    psi = -turn_amp / w * math.cos(w * t)
    psi_dot = turn_amp * math.sin(w * t)
    phi = math.atan(v_air * psi_dot / G)
    theta = math.atan(math.tan(alpha) * math.cos(phi))
    return phi, theta, psi


def _air_ned(t, v_air, alpha, turn_amp, w):
    r_eb = dcm_body_to_ned(*_attitude(t, v_air, alpha, turn_amp, w))
    return r_eb @ np.array((v_air * math.cos(alpha), 0.0, v_air * math.sin(alpha)))


def constant_wind_flight(duration_s=150.0, wind=(4.0, -3.0, 0.0), v_air=20.0, alpha=0.03,
                         imu_hz=50.0, gnss_hz=10.0, turn_amp=0.3, turn_period_s=40.0,
                         t0=1.7e9, accel_noise=0.0, seed=0):
    """Samples of the flight and its truth (t, true airspeed). Rates and accelerations
    are central differences (h = 1e-5 s) of the analytic attitude and velocity."""
    rng = np.random.default_rng(seed)
    out = [S.LandedSample(t0, t0, False, "test")]
    n = int(duration_s * imu_hz)
    gnss_every = int(round(imu_hz / gnss_hz))
    w = 2 * math.pi / turn_period_s
    h = 1e-5
    args = (v_air, alpha, turn_amp, w)
    truth = []
    for k in range(n):
        t = k / imu_hz
        phi, theta, psi = _attitude(t, *args)
        e1, e0 = _attitude(t + h, *args), _attitude(t - h, *args)
        phi_dot, theta_dot, psi_dot = ((a - b) / (2 * h) for a, b in zip(e1, e0, strict=True))
        p = phi_dot - psi_dot * math.sin(theta)
        q = theta_dot * math.cos(phi) + psi_dot * math.cos(theta) * math.sin(phi)
        r = -theta_dot * math.sin(phi) + psi_dot * math.cos(theta) * math.cos(phi)
        v_g = _air_ned(t, *args) + np.array(wind)
        a_ned = (_air_ned(t + h, *args) - _air_ned(t - h, *args)) / (2 * h)
        r_eb = dcm_body_to_ned(phi, theta, psi)
        a_b = r_eb.T @ (a_ned - np.array((0.0, 0.0, G)))
        if accel_noise:
            a_b = a_b + rng.normal(0, accel_noise, 3)
        ts = t0 + t
        out.append(S.AttitudeSample(ts, ts, phi, theta, psi, "test"))
        out.append(S.ImuSample(ts, ts, tuple(a_b), (p, q, r), "test"))
        if k % gnss_every == 0:
            out.append(S.VelocitySample(ts, ts, tuple(v_g), "test"))
        truth.append((ts, v_air))
    return out, np.array(truth)
