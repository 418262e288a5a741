"""What the IMU says about the GNSS: the fix-to-fix velocity change the inertial
sensors cannot explain, for re-admitting a GNSS after a fault and for paper Table 4's
isolation of a GNSS innovation alarm (the model's, not the GNSS's, when the IMU
vouches for the fixes). :class:`GnssIsolation` keeps that state for
:class:`~synthair_companion.monitors.runner.MonitoredPipeline`.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence

import numpy as np

from synthair_companion.core import samples as S
from synthair_companion.core.ekf import GRAVITY_MPS2
from synthair_companion.monitors.config import GnssSection

#: A GNSS velocity change that the IMU cannot explain by more than this [m/s] between
#: two fixes is inconsistent (used to re-admit a GNSS after a fault).
GNSS_CONSISTENCY_MPS = 1.0


def norm3(a: float, b: float, c: float) -> float:
    """``np.linalg.norm`` of a 3-vector as numpy computes it (sqrt of the BLAS dot),
    without its argument handling."""
    x = np.array((a, b, c))
    return math.sqrt(x.dot(x))


def norm3_below(a: float, b: float, c: float, limit: float) -> bool:
    """``norm3(a, b, c) < limit``, the same answer on every machine, with numpy's
    norm computed only near the threshold (this runs for every GNSS fix). The plain
    sum of the three squares and the BLAS dot differ by a few ulps at most, so a sum
    clear of limit^2 by a relative 1e-9 decides; NaN and infinities fall through."""
    ss = a * a + b * b + c * c
    lim2 = limit * limit
    if ss < lim2 * (1.0 - 1e-9):
        return True
    if ss > lim2 * (1.0 + 1e-9):
        return False
    return norm3(a, b, c) < limit


class GnssIsolation:
    """The GNSS fixes against the IMU: the velocity change the IMU explains between
    fixes, each fix's unexplained change over the isolation window, the GNSS
    innovation sigma and the last jolt of the force model."""

    def __init__(self, cfg: GnssSection):
        self.cfg = cfg
        #: the last fix
        self.prev: S.VelocitySample | None = None
        #: velocity change the IMU explains since the last fix [m/s], NED
        self.dv_imu = [0.0, 0.0, 0.0]
        #: GNSS innovation sigma of the last step with GNSS rows [m/s]
        self.sigma = 0.0
        #: (time, NED velocity change the IMU cannot explain [m/s]) of each recent fix
        self.unexplained: list[tuple[float, float, float, float]] = []
        #: last step time a fused model axis's innovation exceeded model_jolt_sigma
        self.model_jolt_t = -math.inf

    def imu_step(self, rotation: Sequence[Sequence[float]], accel: Sequence[float],
                 dt: float) -> None:
        """Add a step's velocity change the IMU explains: (R_Eb a + g) dt, on floats."""
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation
        ax, ay, az = accel
        dv = self.dv_imu
        dv[0] += (r00 * ax + r01 * ay + r02 * az) * dt
        dv[1] += (r10 * ax + r11 * ay + r12 * az) * dt
        dv[2] += (r20 * ax + r21 * ay + r22 * az + GRAVITY_MPS2) * dt

    def fix(self, s: S.VelocitySample, frozen: bool) -> bool:
        """Take a fix; True when it is consistent with the IMU (and not frozen)."""
        prev = self.prev
        if prev is not None:
            # the fix-to-fix change the IMU cannot explain (numpy's norm where it decides)
            (vn, ve, vd), (pn, pe, pd) = s.vel_ned_mps, prev.vel_ned_mps
            dvi = self.dv_imu
            dd = vd - pd
            if not math.isfinite(dd):
                dd = dvi[2] = 0.0
            e0, e1, e2 = vn - pn - dvi[0], ve - pe - dvi[1], dd - dvi[2]
            limit = self.limit()
            consistent = norm3_below(e0, e1, e2, limit) and not frozen
            hist = self.unexplained
            hist.append((s.t_s, e0, e1, e2))
            w = self.cfg.isolation_window_s
            while hist and hist[0][0] < s.t_s - w:
                hist.pop(0)
        else:
            consistent = not frozen
        self.prev = s
        self.dv_imu = [0.0, 0.0, 0.0]
        return consistent

    def limit(self) -> float:
        """Largest fix-to-fix velocity change the IMU may leave unexplained [m/s]: a
        noisy IMU (the innovation sigma says how noisy) explains less."""
        return max(GNSS_CONSISTENCY_MPS, 3.0 * self.sigma)

    def model_step(self, t_s: float, innovations: Mapping[str, tuple[float, float]],
                   used: Collection[str], axes: Sequence[str]) -> None:
        """Note a jolt of the force model: a fused model axis whose innovation exceeds
        model_jolt_sigma (y^2 > k^2 S)."""
        k = self.cfg.model_jolt_sigma
        for name in axes:
            y_s = innovations.get(name)
            if (y_s is not None and name in used
                    and y_s[0] * y_s[0] > k * k * y_s[1]):
                self.model_jolt_t = t_s

    def model_not_gnss(self, t_s: float) -> bool:
        """Paper Table 4 isolation of a GNSS innovation alarm: a failed GNSS disturbs
        the V^E innovations only, a force model that is wrong for a moment (a term
        switching, an unmodelled lag) disturbs its specific-force innovation first and
        then, through the state it drags, the V^E ones. The alarm is the model's, not
        the GNSS's, when a fused model axis had an innovation above model_jolt_sigma
        within isolation_window_s *and* the IMU explains every GNSS velocity change of
        that window (the sum of the fixes' unexplained changes, |dv_GNSS - dv_IMU|,
        below the re-admission limit): a GNSS that agrees with the inertial sensors
        is not the sensor at fault. A zeroed fix is 10-20 m/s unexplained, a frozen
        one in a turn grows by the turn's acceleration; both stay GNSS faults."""
        c = self.cfg
        if not c.imu_isolation or t_s - self.model_jolt_t > c.isolation_window_s:
            return False
        hist = self.unexplained
        if not hist:
            return False
        limit = self.limit()
        e0 = e1 = e2 = 0.0
        for _, a, b, d in hist:
            if not norm3_below(a, b, d, limit):
                return False  # one fix the IMU cannot explain: the GNSS jumped
            e0, e1, e2 = e0 + a, e1 + b, e2 + d
        return norm3_below(e0, e1, e2, limit)
