"""Persistence of excitation of the kinematic wind estimate (Borup et al. Section V).

Without a force model, GNSS and inertia make the wind observable only through changes
of the direction of flight: with the air velocity turning in a constant wind, the
ground velocity changes by a different amount than the air velocity, and the two
separate. What carries the information is the course over the ground turning, not the
heading: a lateral gust turns the nose into the local air while the track stays, and
attitude noise or yaw turns in hover turn the heading with no ground speed at all.

The measure: the span (max - min) of the unwrapped ground course since the filter
started, from GNSS velocities while the ground speed is at least ``min_speed_mps``
(below it the course is noise: 5 cm/s of velocity noise is 0.6 deg at 5 m/s). A span,
not a sum of |changes|: jitter back and forth adds nothing, a 90 deg turn or S-turns
of +-45 deg give 90 deg.
"""

from __future__ import annotations

import math


class CourseSpan:
    __slots__ = ("min_speed_mps", "_last", "_unwrapped", "_lo", "_hi")

    def __init__(self, min_speed_mps: float = 5.0):
        self.min_speed_mps = min_speed_mps
        self.reset()

    def reset(self) -> None:
        self._last: float | None = None
        self._unwrapped = 0.0
        self._lo = 0.0
        self._hi = 0.0

    def update(self, vn_mps: float, ve_mps: float) -> None:
        """Fold in one GNSS ground velocity (NED north and east) [m/s]."""
        if not (math.isfinite(vn_mps) and math.isfinite(ve_mps)):
            return
        if math.hypot(vn_mps, ve_mps) < self.min_speed_mps:
            return
        course = math.atan2(ve_mps, vn_mps)
        if self._last is not None:
            d = (course - self._last + math.pi) % (2.0 * math.pi) - math.pi
            self._unwrapped += d
            self._lo = min(self._lo, self._unwrapped)
            self._hi = max(self._hi, self._unwrapped)
        self._last = course

    @property
    def span_deg(self) -> float:
        """How far the course has swept since the start (or the last reset) [deg]."""
        return math.degrees(self._hi - self._lo)
