"""In-air detection: the filter starts at takeoff and holds on the ground (paper V.C).

The autopilot's own landed state (EXTENDED_SYS_STATE) wins where it reports one.
Otherwise: airborne when ground speed or height above home exceeds its threshold for
``hold_s``; landed when both are below a fifth of their threshold for 3 s. A stream
whose first evidence already says "airborne" (a log that starts in flight) is
airborne from its first sample.

``near_ground`` tells the pitot monitor where no verdict can be right (issue 17): the
ground reaction is in the accelerometer, so no estimate of the airspeed holds there,
and the pitot reads the wind over a vehicle at rest.
"""

from __future__ import annotations

import math

from synthair_companion.core import samples as S
from synthair_companion.settings.profile import TakeoffSection

_LANDING_HOLD_S = 3.0


class TakeoffDetector:
    def __init__(self, cfg: TakeoffSection):
        self.cfg = cfg
        self.in_air = False
        self._decided = False
        self._since: float | None = None
        self._landed_state: bool | None = None
        self._taking_off_or_landing = False
        self._rel_alt: float | None = None
        self._ground_speed: float | None = None

    @property
    def near_ground(self) -> bool:
        """On the ground, or close enough that it may touch it: the autopilot reports
        taking off or landing (MAV_LANDED_STATE_TAKEOFF or _LANDING) and the height above
        home is below ``min_rel_alt_m`` or unknown; without a landed state, below
        ``min_rel_alt_m`` and slower than ``min_ground_speed_mps`` over the ground (a
        vertical takeoff or landing; a fixed-wing low pass is not near the ground)."""
        if not self.in_air:
            return True
        cfg, h = self.cfg, self._rel_alt
        if self._landed_state is not None:
            return self._taking_off_or_landing and (h is None or h < cfg.min_rel_alt_m)
        return (h is not None and h < cfg.min_rel_alt_m and self._ground_speed is not None
                and self._ground_speed < cfg.min_ground_speed_mps)

    def landed(self, s: S.LandedSample) -> None:
        if self.cfg.use_landed_state:
            self._landed_state = s.on_ground
            self._taking_off_or_landing = s.taking_off_or_landing
            self.in_air = not s.on_ground
            self._decided = True

    def altitude(self, s: S.AltitudeSample) -> None:
        self._rel_alt = s.rel_alt_m

    def velocity(self, s: S.VelocitySample) -> None:
        vn, ve, _ = s.vel_ned_mps
        gs = self._ground_speed = math.hypot(vn, ve)
        if self._landed_state is not None:
            return
        alt = self._rel_alt if self._rel_alt is not None else 0.0
        cfg = self.cfg
        flying = gs >= cfg.min_ground_speed_mps or alt >= cfg.min_rel_alt_m
        if not self._decided:
            self._decided = True
            self.in_air = flying
            return
        if not self.in_air:
            want, hold = flying, cfg.hold_s
        else:
            want = gs < cfg.min_ground_speed_mps / 5 and alt < cfg.min_rel_alt_m / 5
            hold = _LANDING_HOLD_S
        if not want:
            self._since = None
            return
        if self._since is None:
            self._since = s.t_s
        if s.t_s - self._since >= hold:
            self.in_air = not self.in_air
            self._since = None
