"""Guidance legs: the context guidance sees, the leg interface, the ground and the
VTOL legs (takeoff, hover, transitions, skewed flight, landing). The fixed-wing legs
are in ``fw_legs``; ``scenarios`` strings legs into flights.

Each leg turns the current state into a :class:`~synthair_companion.sim.control.Command`
(position/velocity loops, transition logic). Position hold (SI, NED):
``v_des = v_ref + 0.8 (p_ref - p)``, ``p_ref`` moving towards the leg's set-points at
most at the leg's speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.sim.control import Command, clip, groundspeed_for, wrap_pi

VTOL_MC = mavlink.MAV_VTOL_STATE_MC
VTOL_FW = mavlink.MAV_VTOL_STATE_FW
VTOL_TO_FW = mavlink.MAV_VTOL_STATE_TRANSITION_TO_FW
VTOL_TO_MC = mavlink.MAV_VTOL_STATE_TRANSITION_TO_MC


@dataclass
class Ctx:
    """What guidance sees each step (set by the engine)."""

    t: float = 0.0
    p: tuple = (0.0, 0.0, 0.0)
    v: tuple = (0.0, 0.0, 0.0)
    #: Autopilot's air velocity estimate (NED) and airspeed [m/s].
    air: tuple = (0.0, 0.0, 0.0)
    va: float = 0.0
    #: Mean wind at the vehicle (NED) [m/s] (the autopilot's wind estimate).
    wind: tuple = (0.0, 0.0, 0.0)
    skew: float = 0.0
    #: Hover thrust / weight (for the end of a transition).
    hover_fraction: float = 1.0
    on_ground: bool = True
    ground_since: float = 0.0
    spec: object = None
    #: Physics step [s].
    dt: float = 0.02

    @property
    def h(self) -> float:
        return -self.p[2]

    def into_wind(self) -> float:
        wn, we = self.wind[0], self.wind[1]
        if math.hypot(wn, we) < 0.5:
            return 0.0
        return math.atan2(-we, -wn)


def alt_rate(h_ref: float, h: float, k: float = 0.4, vmax: float = 2.5) -> float:
    """v_d command [m/s] (down positive) to reach height h_ref."""
    return -clip(k * (h_ref - h), -vmax, vmax)


def waypoint_ahead(leg, c: Ctx, accept_m: float) -> tuple[float, float]:
    """The waypoint a looping leg flies to (``leg.wps[leg.i]``): once within
    ``accept_m`` of it, or past it along the path from ``leg.prev`` (a waypoint missed
    wide, which the path follower would otherwise chase along the line forever), it
    becomes ``leg.prev`` (the start of the path) and the next one, in a loop, is the
    target."""
    b = leg.wps[leg.i]
    a = leg.prev
    tn, te = b[0] - a[0], b[1] - a[1]
    along = (c.p[0] - a[0]) * tn + (c.p[1] - a[1]) * te  # |b - a| x the distance along
    if (math.hypot(b[0] - c.p[0], b[1] - c.p[1]) < accept_m
            or along > tn * tn + te * te):
        leg.prev = b
        leg.i = (leg.i + 1) % len(leg.wps)
        b = leg.wps[leg.i]
    return b


class Leg:
    """Base: ``start`` once, then ``command`` every step until ``done``."""

    name = "leg"
    mode_name = "QLOITER"
    vtol_state = VTOL_MC
    landing = False

    def start(self, c: Ctx) -> None:
        self.t0 = c.t
        self.p0 = c.p

    def command(self, c: Ctx) -> Command:  # pragma: no cover - abstract
        raise NotImplementedError

    def done(self, c: Ctx) -> bool:
        return False


class Ground(Leg):
    name = "ground"

    def __init__(self, duration: float | None, arm_after: float | None = 2.0,
                 phase: str = "hover", heading_deg: float | None = None, armed: bool = True):
        self.duration, self.arm_after, self.phase = duration, arm_after, phase
        self.heading = math.radians(heading_deg) if heading_deg is not None else None
        self.armed_leg = armed

    def armed(self, c: Ctx) -> bool:
        return self.armed_leg and self.arm_after is not None and c.t - self.t0 >= self.arm_after

    def command(self, c: Ctx) -> Command:
        return Command("ground", self.phase, psi_cmd=self.heading, motors_on=self.armed(c),
                       skew_cmd=0.0 if self.phase == "hover" else None)

    def done(self, c: Ctx) -> bool:
        return self.duration is not None and c.t - self.t0 >= self.duration


class VtolTakeoff(Leg):
    name = "takeoff"
    mode_name = "QLOITER"

    def __init__(self, alt: float, climb: float = 1.5):
        self.alt, self.climb = alt, climb

    def start(self, c: Ctx) -> None:
        super().start(c)
        self.psi = c.into_wind()

    def command(self, c: Ctx) -> Command:
        en, ee = self.p0[0] - c.p[0], self.p0[1] - c.p[1]
        vd = alt_rate(self.alt, c.h, 0.8, self.climb)
        return Command("vtol", "hover", v_des=(clip(0.8 * en, -2, 2), clip(0.8 * ee, -2, 2), vd),
                       psi_cmd=self.psi, skew_cmd=0.0)

    def done(self, c: Ctx) -> bool:
        return abs(self.alt - c.h) < 0.6 and abs(c.v[2]) < 0.4


@dataclass
class Move:
    """A hover set-point change at ``at_s`` after the leg start: offsets from the leg's
    start position [m], height change [m] and yaw offset from into-wind [deg]."""

    at_s: float
    dn: float = 0.0
    de: float = 0.0
    dh: float = 0.0
    dyaw_deg: float = 0.0


class Hover(Leg):
    name = "hover"
    mode_name = "QLOITER"

    def __init__(self, duration: float, moves: list[Move] | None = None, speed: float = 2.5):
        self.duration, self.moves, self.speed = duration, moves or [], speed

    def start(self, c: Ctx) -> None:
        super().start(c)
        self.ref = [c.p[0], c.p[1], c.p[2]]
        self.psi0 = c.into_wind()
        self.psi = self.psi0

    def command(self, c: Ctx) -> Command:
        el = c.t - self.t0
        tgt = (self.p0[0], self.p0[1], self.p0[2])
        dyaw = 0.0
        for m in self.moves:
            if el >= m.at_s:
                tgt = (self.p0[0] + m.dn, self.p0[1] + m.de, self.p0[2] - m.dh)
                dyaw = m.dyaw_deg
        # Move the reference towards the target at the leg speed (a smooth set-point).
        d = [tgt[i] - self.ref[i] for i in range(3)]
        dist = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        vref = [0.0, 0.0, 0.0]
        if dist > 1e-6:
            step = min(dist, self.speed * c.dt)
            vref = [d[i] / dist * self.speed if dist > 0.5 else 0.0 for i in range(3)]
            for i in range(3):
                self.ref[i] += d[i] / dist * step
        # Yaw slews at 15 deg/s.
        want = self.psi0 + math.radians(dyaw)
        err = wrap_pi(want - self.psi)
        self.psi += clip(err, -math.radians(15) * c.dt, math.radians(15) * c.dt)
        v_des = tuple(clip(vref[i] + 0.8 * (self.ref[i] - c.p[i]), -4.0, 4.0) for i in range(3))
        return Command("vtol", "hover", v_des=v_des, psi_cmd=self.psi, skew_cmd=0.0)

    def done(self, c: Ctx) -> bool:
        return c.t - self.t0 >= self.duration


class Transition(Leg):
    """Forward transition along ``course`` (None: into the wind + 20 deg): pitch hold,
    propeller accelerates, the wing takes over; done when the wing carries the
    vehicle at the fixed-wing minimum airspeed (and, VSQP, the skew is >= 85 deg)."""

    name = "transition"
    mode_name = "AUTO"
    vtol_state = VTOL_TO_FW

    def __init__(self, alt: float, course_deg: float | None = None, accel: float = 2.5,
                 timeout: float = 40.0):
        self.alt, self.course_deg, self.accel, self.timeout = alt, course_deg, accel, timeout

    def start(self, c: Ctx) -> None:
        super().start(c)
        self.course = (math.radians(self.course_deg) if self.course_deg is not None
                       else c.into_wind() + math.radians(20.0))

    def command(self, c: Ctx) -> Command:
        dn, de = math.cos(self.course), math.sin(self.course)
        along = c.v[0] * dn + c.v[1] * de
        spec = c.spec
        a = self.accel if c.va < spec.fw_min_mps + 1.5 else 0.0
        vs = along + 1.0 if a > 0 else along
        vd = alt_rate(self.alt, c.h, 0.4, 1.0)
        return Command("vtol", "transition", v_des=(vs * dn, vs * de, vd),
                       a_ff=(a * dn, a * de, 0.0), psi_cmd=self.course,
                       pitch_hold=math.radians(spec.transition_pitch_deg))

    def done(self, c: Ctx) -> bool:
        spec = c.spec
        ok = c.va >= spec.fw_min_mps and c.hover_fraction < 0.2
        if spec.has_skew_actuator:
            ok = ok and c.skew >= math.radians(85.0)
        return ok or c.t - self.t0 > self.timeout




class BackTransition(Leg):
    """Propeller off and pitch level while the airspeed is high (drag slows the
    vehicle, the hover rotors take the weight as lift fades), then a pitch-up hover
    brake; done below the vehicle's hover airspeed + 2 m/s and 1.5 m/s ground speed."""

    name = "back-transition"
    mode_name = "QLOITER"
    vtol_state = VTOL_TO_MC

    def __init__(self, timeout: float = 40.0):
        self.timeout = timeout

    def start(self, c: Ctx) -> None:
        super().start(c)
        sp = math.hypot(c.v[0], c.v[1])
        self.dir = (c.v[0] / sp, c.v[1] / sp) if sp > 0.5 else (1.0, 0.0)
        self.psi = math.atan2(c.air[1], c.air[0]) if c.va > 3 else c.into_wind()
        self.h = c.h

    def command(self, c: Ctx) -> Command:
        along = c.v[0] * self.dir[0] + c.v[1] * self.dir[1]
        vs = max(along - 1.5, 0.0)
        vd = alt_rate(self.h, c.h, 0.4, 1.0)
        hold = 0.0 if c.va > 10.0 else None
        return Command("vtol", "transition", v_des=(vs * self.dir[0], vs * self.dir[1], vd),
                       a_ff=(-1.0 * self.dir[0], -1.0 * self.dir[1], 0.0) if vs > 0 else
                       (0.0, 0.0, 0.0), psi_cmd=self.psi, pitch_hold=hold, prop_off=True)

    def done(self, c: Ctx) -> bool:
        sp = math.hypot(c.v[0], c.v[1])
        return (c.va < c.spec.hover_max_mps + 2.0 and sp < 1.5) or c.t - self.t0 > self.timeout


class SkewedFlight(Leg):
    """VSQP flight with the wing held at a skew between 30 and 60 deg (hover rotors
    carry the rest), around a polygon at ``va`` with the nose into the relative wind."""

    name = "skewed"
    mode_name = "AUTO"
    vtol_state = VTOL_TO_FW

    def __init__(self, waypoints, alt: float, va: float, duration: float,
                 skews_deg=(45.0, 30.0, 60.0, 40.0, 55.0), skew_period_s: float = 25.0):
        self.wps, self.alt, self.va, self.duration = waypoints, alt, va, duration
        self.skews, self.period = skews_deg, skew_period_s

    def start(self, c: Ctx) -> None:
        super().start(c)
        self.i = 0
        self.prev = (c.p[0], c.p[1])

    def command(self, c: Ctx) -> Command:
        b = waypoint_ahead(self, c, 25.0)
        a = self.prev
        tn, te = b[0] - a[0], b[1] - a[1]
        ln = max(math.hypot(tn, te), 1e-6)
        tn, te = tn / ln, te / ln
        s = (c.p[0] - a[0]) * tn + (c.p[1] - a[1]) * te
        dn, de = a[0] + (s + 30.0) * tn - c.p[0], a[1] + (s + 30.0) * te - c.p[1]
        d = max(math.hypot(dn, de), 1e-6)
        dn, de = dn / d, de / d
        el = c.t - self.t0
        # Ramp the airspeed up over 8 s from where the leg started.
        va = min(self.va, 4.0 + 1.0 * el)
        vg = groundspeed_for(dn, de, va, c.wind[0], c.wind[1])
        psi = math.atan2(vg * de - c.wind[1], vg * dn - c.wind[0])
        k = int(el // self.period) % len(self.skews)
        skew = math.radians(self.skews[k]) if el > 6.0 else None
        return Command("vtol", "transition", v_des=(vg * dn, vg * de, alt_rate(self.alt, c.h)),
                       psi_cmd=psi, pitch_hold=math.radians(2.0), skew_cmd=skew)

    def done(self, c: Ctx) -> bool:
        return c.t - self.t0 >= self.duration


class Land(Leg):
    name = "land"
    mode_name = "QLAND"
    landing = True

    def __init__(self, fast: float = 1.5, slow: float = 0.5, slow_below_m: float = 6.0):
        self.fast, self.slow, self.slow_below = fast, slow, slow_below_m

    def start(self, c: Ctx) -> None:
        super().start(c)
        self.psi = c.into_wind()

    def command(self, c: Ctx) -> Command:
        en, ee = self.p0[0] - c.p[0], self.p0[1] - c.p[1]
        vd = self.fast if c.h > self.slow_below else self.slow
        return Command("vtol", "hover", v_des=(clip(0.8 * en, -2, 2), clip(0.8 * ee, -2, 2), vd),
                       psi_cmd=self.psi, skew_cmd=0.0)

    def done(self, c: Ctx) -> bool:
        return c.on_ground and c.t - c.ground_since > 1.5
