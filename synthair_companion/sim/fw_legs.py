"""Fixed-wing guidance legs: path following, waypoint missions, loiter, climb-out
and the catapult launch (the leg interface and the VTOL legs are in ``legs``).

Guidance laws (SI, NED):

* path following: a look-ahead point 45 m along the track, direction ``d`` towards
  it, ground speed from the wind triangle ``|V d - w| = V_a`` (control.groundspeed_for),
  ``v_des = V d`` with ``v_d = -clip(0.4 (h_ref - h), +-2.5)``;
* loiter: tangent plus ``2 (r - R) / R`` of the radial direction inward, with the
  centripetal feed-forward ``V^2 / R``.
"""

from __future__ import annotations

import math

from synthair_companion.sim.control import Command, clip, groundspeed_for
from synthair_companion.sim.legs import VTOL_FW, Ctx, Leg, alt_rate, waypoint_ahead


class _PathFollow(Leg):
    mode_name = "AUTO"
    vtol_state = VTOL_FW
    lookahead = 45.0

    def _follow(self, c: Ctx, a: tuple, b: tuple, alt: float, va: float, a_ff=(0.0, 0.0, 0.0)
                ) -> Command:
        tn, te = b[0] - a[0], b[1] - a[1]
        ln = math.hypot(tn, te)
        tn, te = (tn / ln, te / ln) if ln > 1e-6 else (1.0, 0.0)
        rn, re = c.p[0] - a[0], c.p[1] - a[1]
        s = rn * tn + re * te
        la_n = a[0] + (s + self.lookahead) * tn
        la_e = a[1] + (s + self.lookahead) * te
        return self._towards(c, la_n - c.p[0], la_e - c.p[1], alt, va, a_ff)

    def _towards(self, c: Ctx, dn: float, de: float, alt: float, va: float,
                 a_ff=(0.0, 0.0, 0.0)) -> Command:
        d = math.hypot(dn, de)
        dn, de = (dn / d, de / d) if d > 1e-6 else (1.0, 0.0)
        vg = groundspeed_for(dn, de, va, c.wind[0], c.wind[1])
        return Command("fw", "forward", v_des=(vg * dn, vg * de, alt_rate(alt, c.h)),
                       a_ff=a_ff, va_cmd=va)


class Mission(_PathFollow):
    """Fixed-wing waypoints (N, E) [m] from home, flown in a loop at ``alt`` and
    airspeed ``va`` for ``duration`` seconds."""

    name = "mission"

    def __init__(self, waypoints: list[tuple[float, float]], alt: float, va: float,
                 duration: float, accept_m: float = 40.0):
        self.wps, self.alt, self.va, self.duration = waypoints, alt, va, duration
        self.accept = accept_m

    def start(self, c: Ctx) -> None:
        super().start(c)
        self.i = 0
        self.prev = (c.p[0], c.p[1])

    def command(self, c: Ctx) -> Command:
        b = waypoint_ahead(self, c, self.accept)
        return self._follow(c, self.prev, b, self.alt, self.va)

    def done(self, c: Ctx) -> bool:
        return c.t - self.t0 >= self.duration


class Loiter(_PathFollow):
    name = "loiter"
    mode_name = "LOITER"

    def __init__(self, center: tuple[float, float], radius: float, alt: float, va: float,
                 duration: float, clockwise: bool = True):
        self.center, self.radius, self.alt, self.va = center, radius, alt, va
        self.duration, self.cw = duration, clockwise

    def command(self, c: Ctx) -> Command:
        rn, re = c.p[0] - self.center[0], c.p[1] - self.center[1]
        r = max(math.hypot(rn, re), 1e-3)
        rn, re = rn / r, re / r
        tn, te = (-re, rn) if self.cw else (re, -rn)
        k = clip(2.0 * (r - self.radius) / self.radius, -2.0, 2.0)
        dn, de = tn - k * rn, te - k * re
        vg = groundspeed_for(tn, te, self.va, c.wind[0], c.wind[1])
        cen = vg * vg / self.radius if r < 2.0 * self.radius else 0.0
        return self._towards(c, dn, de, self.alt, self.va, (-cen * rn, -cen * re, 0.0))

    def done(self, c: Ctx) -> bool:
        return c.t - self.t0 >= self.duration


class FwClimb(_PathFollow):
    """Straight climb-out along the launch heading to ``alt``."""

    name = "climb"
    mode_name = "TAKEOFF"

    def __init__(self, alt: float, va: float, heading_deg: float):
        self.alt, self.va, self.heading = alt, va, math.radians(heading_deg)

    def command(self, c: Ctx) -> Command:
        cmd = self._towards(c, math.cos(self.heading), math.sin(self.heading), self.alt, self.va)
        return cmd

    def done(self, c: Ctx) -> bool:
        return c.h >= self.alt - 3.0


class RailLaunch(Leg):
    """Catapult: ``accel`` [m/s^2] along the heading for ``duration`` s."""

    name = "launch"
    mode_name = "TAKEOFF"
    vtol_state = 0

    def __init__(self, accel: float = 30.0, duration: float = 0.55, heading_deg: float = 0.0):
        self.accel, self.duration, self.heading = accel, duration, math.radians(heading_deg)

    def command(self, c: Ctx) -> Command:
        return Command("rail", "forward", psi_cmd=self.heading, rail_accel=self.accel)

    def done(self, c: Ctx) -> bool:
        return c.t - self.t0 >= self.duration
