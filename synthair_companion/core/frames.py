"""Rotations between body FRD and NED (aerospace ZYX Euler convention)."""

from __future__ import annotations

import math

import numpy as np

Mat3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


def dcm_rows(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Mat3:
    """R_Eb as nested tuples of floats (rows), for scalar code on the hot path."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return (
        (cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy),
        (cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy),
        (-sp, sr * cp, cr * cp),
    )


def dcm_body_to_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """R_Eb: v_ned = R_Eb @ v_body (paper Eq. 2), ZYX Euler angles."""
    return np.array(dcm_rows(roll_rad, pitch_rad, yaw_rad))


def euler_rates(
    roll_rad: float, pitch_rad: float, gyro_frd_radps: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Euler angle rates [rad/s] from body rates p, q, r (ZYX kinematics).

    Near pitch = +-90 deg the mapping is singular; cos(pitch) is floored so the
    propagation stays finite (attitude is re-anchored at every ATTITUDE sample).
    """
    p, q, r = gyro_frd_radps
    sr, cr = math.sin(roll_rad), math.cos(roll_rad)
    cp = math.cos(pitch_rad)
    if abs(cp) < 1e-3:
        cp = math.copysign(1e-3, cp)
    tp = math.sin(pitch_rad) / cp
    return (
        p + (q * sr + r * cr) * tp,
        q * cr - r * sr,
        (q * sr + r * cr) / cp,
    )


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
