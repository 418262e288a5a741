"""Plausibility at the pipeline's entry: every sample source, not only MAVLink.

A sample that is non-finite or physically impossible is rejected (and counted by the
caller) before it reaches the synchroniser, so no NaN or absurd value enters the state.
"""

from __future__ import annotations

import math

from synthair_companion.core import samples as S

#: Plausibility limits at the pipeline's entry (every sample source, not only MAVLink):
#: 16 g, 35 rad/s, 150 m/s, 300 m/s of airspeed, 30 000 RPM.
_LIMITS = {"accel": 16 * 9.80665, "gyro": 35.0, "vel": 150.0, "tas": 300.0, "rpm": 30_000.0}


def _ok(values, limit: float) -> bool:
    return all(math.isfinite(v) and abs(v) <= limit for v in values)


_ACC_LIM, _GYR_LIM, _VEL_LIM = _LIMITS["accel"], _LIMITS["gyro"], _LIMITS["vel"]
_TAS_LIM, _RPM_LIM = _LIMITS["tas"], _LIMITS["rpm"]


def plausible(s) -> bool:
    """Reject non-finite or physically impossible samples before they reach the state.

    ``abs(v) <= limit`` is False for NaN and infinities, so it is the whole test; the
    sample types are told apart by exact type first (this runs for every sample)."""
    t = type(s)
    if t is S.ImuSample:
        ax, ay, az = s.accel_frd_mps2
        gx, gy, gz = s.gyro_frd_radps
        return (abs(ax) <= _ACC_LIM and abs(ay) <= _ACC_LIM and abs(az) <= _ACC_LIM
                and abs(gx) <= _GYR_LIM and abs(gy) <= _GYR_LIM and abs(gz) <= _GYR_LIM)
    if t is S.AttitudeSample:
        return abs(s.roll_rad) <= 10.0 and abs(s.pitch_rad) <= 10.0 and abs(s.yaw_rad) <= 10.0
    if t is S.VelocitySample:
        vn, ve, vd = s.vel_ned_mps
        return (abs(vn) <= _VEL_LIM and abs(ve) <= _VEL_LIM
                and (math.isnan(vd) or abs(vd) <= _VEL_LIM))
    if t is S.PitotSample:
        return abs(s.tas_mps) <= _TAS_LIM and abs(s.eas_mps) <= _TAS_LIM
    if t is S.RpmSample:
        return abs(s.rpm) <= _RPM_LIM
    if t is S.SkewSample:
        return abs(s.skew_rad) <= 10.0
    if t in _TIME_ONLY:
        return math.isfinite(s.t_s)
    return plausible_any(s)


#: Sample types checked for a finite time only (what ``plausible_any`` ends with for
#: them, without its chain of isinstance tests: these come at 20-40 % of the IMU rate).
_TIME_ONLY = frozenset((S.AirSample, S.AltitudeSample, S.LandedSample,
                        S.ReferenceWindSample))


def plausible_any(s) -> bool:
    """:func:`plausible` for subclasses of the sample types (and everything else)."""
    if isinstance(s, S.ImuSample):
        return _ok(s.accel_frd_mps2, _LIMITS["accel"]) and _ok(s.gyro_frd_radps, _LIMITS["gyro"])
    if isinstance(s, S.AttitudeSample):
        return _ok((s.roll_rad, s.pitch_rad, s.yaw_rad), 10.0)
    if isinstance(s, S.VelocitySample):
        vn, ve, vd = s.vel_ned_mps
        return _ok((vn, ve), _LIMITS["vel"]) and (math.isnan(vd) or _ok((vd,), _LIMITS["vel"]))
    if isinstance(s, S.PitotSample):
        return _ok((s.tas_mps, s.eas_mps), _LIMITS["tas"])
    if isinstance(s, S.RpmSample):
        return _ok((s.rpm,), _LIMITS["rpm"])
    if isinstance(s, S.SkewSample):
        return _ok((s.skew_rad,), 10.0)
    return math.isfinite(s.t_s)
