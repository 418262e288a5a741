"""Scenarios: a vehicle, an atmosphere and a sequence of guidance legs.

Each leg turns the current state into a :class:`~synthair_companion.sim.control.Command`
(position/velocity loops, path following with the wind triangle, transition logic).
Scenario builders take the requested total duration and share it between the
flexible legs (hover time, cruise time); the fixed parts (takeoff, transitions,
landing) take what they take, and the simulation always stops at the duration.

Guidance laws (SI, NED):

* position hold: ``v_des = v_ref + 0.8 (p_ref - p)``, ``p_ref`` moving towards the
  leg's set-points at most at the leg's speed;
* path following: a look-ahead point 45 m along the track, direction ``d`` towards
  it, ground speed from the wind triangle ``|V d - w| = V_a`` (control.groundspeed_for),
  ``v_des = V d`` with ``v_d = -clip(0.4 (h_ref - h), +-2.5)``;
* loiter: tangent plus ``2 (r - R) / R`` of the radial direction inward, with the
  centripetal feed-forward ``V^2 / R``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.sim.control import Command, groundspeed_for, wrap_pi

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


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


def _alt_rate(h_ref: float, h: float, k: float = 0.4, vmax: float = 2.5) -> float:
    """v_d command [m/s] (down positive) to reach height h_ref."""
    return -_clip(k * (h_ref - h), -vmax, vmax)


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
        vd = _alt_rate(self.alt, c.h, 0.8, self.climb)
        return Command("vtol", "hover", v_des=(_clip(0.8 * en, -2, 2), _clip(0.8 * ee, -2, 2), vd),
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
        self.psi += _clip(err, -math.radians(15) * c.dt, math.radians(15) * c.dt)
        v_des = tuple(_clip(vref[i] + 0.8 * (self.ref[i] - c.p[i]), -4.0, 4.0) for i in range(3))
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
        vd = _alt_rate(self.alt, c.h, 0.4, 1.0)
        return Command("vtol", "transition", v_des=(vs * dn, vs * de, vd),
                       a_ff=(a * dn, a * de, 0.0), psi_cmd=self.course,
                       pitch_hold=math.radians(spec.transition_pitch_deg))

    def done(self, c: Ctx) -> bool:
        spec = c.spec
        ok = c.va >= spec.fw_min_mps and c.hover_fraction < 0.2
        if spec.has_skew_actuator:
            ok = ok and c.skew >= math.radians(85.0)
        return ok or c.t - self.t0 > self.timeout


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
        return Command("fw", "forward", v_des=(vg * dn, vg * de, _alt_rate(alt, c.h)),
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
        b = self.wps[self.i]
        if math.hypot(b[0] - c.p[0], b[1] - c.p[1]) < self.accept:
            self.prev = b
            self.i = (self.i + 1) % len(self.wps)
            b = self.wps[self.i]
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
        k = _clip(2.0 * (r - self.radius) / self.radius, -2.0, 2.0)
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
        vd = _alt_rate(self.h, c.h, 0.4, 1.0)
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
        b = self.wps[self.i]
        if math.hypot(b[0] - c.p[0], b[1] - c.p[1]) < 25.0:
            self.prev = b
            self.i = (self.i + 1) % len(self.wps)
            b = self.wps[self.i]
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
        return Command("vtol", "transition", v_des=(vg * dn, vg * de, _alt_rate(self.alt, c.h)),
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
        return Command("vtol", "hover", v_des=(_clip(0.8 * en, -2, 2), _clip(0.8 * ee, -2, 2), vd),
                       psi_cmd=self.psi, skew_cmd=0.0)

    def done(self, c: Ctx) -> bool:
        return c.on_ground and c.t - c.ground_since > 1.5


# ---------------------------------------------------------------------- scenarios
@dataclass
class Scenario:
    """A named flight: vehicle, atmosphere and legs (built for a duration)."""

    name: str
    vehicle: str
    description: str
    default_duration_s: float
    wind_mps: float
    wind_from_deg: float
    turbulence: str
    legs: list[Leg] = field(default_factory=list)
    #: Start on a launch rail 1.5 m above ground (fixed wing) instead of the ground.
    rail_start: bool = False
    heading_deg: float = 0.0
    #: Home latitude, longitude [deg] and altitude AMSL [m].
    home: tuple[float, float, float] = (52.0, 4.37, 150.0)


def _split(duration: float, fixed: float, hover_share: float, hover_min: float,
           hover_max: float, fw_min: float) -> tuple[float, float]:
    budget = max(duration - fixed, 0.0)
    hover = _clip(hover_share * budget, hover_min, hover_max)
    return hover, max(budget - hover, fw_min)


def _vsqp_transition(d: float) -> list[Leg]:
    hover_s, fw_s = _split(d, 125.0, 0.25, 10.0, 60.0, 20.0)
    return [
        Ground(6.0, arm_after=2.0),
        VtolTakeoff(25.0),
        Hover(hover_s, [Move(0.3 * hover_s, 12.0, 0.0, 0.0, 0.0),
                        Move(0.55 * hover_s, 12.0, 10.0, 3.0, 40.0),
                        Move(0.8 * hover_s, 0.0, 0.0, 0.0, 0.0)]),
        Transition(40.0),
        Mission([(350.0, -250.0), (350.0, 450.0), (-100.0, 450.0), (-100.0, -250.0)],
                50.0, 18.0, fw_s),
        BackTransition(),
        Hover(15.0, [Move(6.0, 0.0, 0.0, 0.0, 30.0)]),
        Land(),
        Ground(None, arm_after=None, armed=False),
    ]


def _vsqp_hover(d: float) -> list[Leg]:
    hover_s = max(d - 45.0, 10.0)
    k = hover_s / 8.0
    moves = [Move(1 * k, 20.0, 0.0, 0.0, 0.0), Move(2 * k, 20.0, 20.0, 5.0, 60.0),
             Move(3 * k, 0.0, 20.0, 5.0, -60.0), Move(4 * k, 0.0, 0.0, 0.0, 0.0),
             Move(5 * k, -15.0, 10.0, -5.0, 90.0), Move(6 * k, 0.0, 0.0, 0.0, 0.0),
             Move(7 * k, 10.0, -10.0, 0.0, -30.0)]
    return [Ground(6.0), VtolTakeoff(20.0), Hover(hover_s, moves, speed=3.0), Land(),
            Ground(None, arm_after=None, armed=False)]


def _vsqp_skewed(d: float) -> list[Leg]:
    hover_s, sk_s = _split(d, 75.0, 0.1, 8.0, 20.0, 20.0)
    return [
        Ground(6.0), VtolTakeoff(25.0), Hover(hover_s),
        SkewedFlight([(200.0, 0.0), (200.0, 250.0), (-50.0, 250.0), (-50.0, 0.0)], 30.0, 12.0,
                     sk_s),
        BackTransition(), Hover(8.0), Land(), Ground(None, arm_after=None, armed=False),
    ]


def _quadplane(d: float) -> list[Leg]:
    hover_s, fw_s = _split(d, 115.0, 0.2, 10.0, 40.0, 20.0)
    return [
        Ground(6.0), VtolTakeoff(30.0),
        Hover(hover_s, [Move(0.5 * hover_s, 10.0, 10.0, 0.0, 30.0)]),
        Transition(60.0, course_deg=40.0),
        Mission([(700.0, 300.0), (300.0, 1000.0), (-400.0, 600.0), (-150.0, -250.0)],
                80.0, 22.0, fw_s),
        BackTransition(), Hover(15.0), Land(), Ground(None, arm_after=None, armed=False),
    ]


def _fw_loiter(d: float) -> list[Leg]:
    return [
        Ground(4.0, arm_after=1.0, phase="forward", heading_deg=300.0),
        RailLaunch(heading_deg=300.0), FwClimb(80.0, 18.0, 300.0),
        Loiter((300.0 * math.cos(math.radians(300)), 300.0 * math.sin(math.radians(300))),
               120.0, 80.0, 20.0, max(d, 10.0)),
    ]


def _fw_straight(d: float) -> list[Leg]:
    return [
        Ground(4.0, arm_after=1.0, phase="forward", heading_deg=300.0),
        RailLaunch(heading_deg=300.0), FwClimb(100.0, 18.0, 300.0),
        Mission([(-200.0, 346.0), (1179.0, 1503.0)], 100.0, 22.0, max(d, 10.0), accept_m=60.0),
    ]


_BUILDERS = {
    "vsqp-transition": ("vsqp", "VSQP: takeoff, hover, transition by the skew schedule "
                        "0->90 deg, forward flight circuit, back-transition, hover, landing",
                        300.0, 6.0, 270.0, "moderate", _vsqp_transition),
    "vsqp-hover-wind": ("vsqp", "VSQP: hover in 8 m/s wind, position and yaw changes, landing",
                        240.0, 8.0, 200.0, "moderate", _vsqp_hover),
    "vsqp-skewed": ("vsqp", "VSQP: sustained 30-60 deg wing skew at 12 m/s around a polygon "
                    "(paper flight 4), 9 m/s wind", 240.0, 9.0, 250.0, "moderate", _vsqp_skewed),
    "quadplane-mission": ("quadplane", "quadplane: VTOL takeoff, hover, transition, 4-point "
                          "fixed-wing mission at 80 m, back-transition, landing", 300.0, 4.0, 60.0,
                          "light", _quadplane),
    "fixedwing-loiter": ("fixedwing", "fixed wing: catapult launch, climb, loiter r=120 m in "
                         "8 m/s wind", 300.0, 8.0, 120.0, "moderate", _fw_loiter),
    "fixedwing-straight": ("fixedwing", "fixed wing: catapult launch, long straight legs "
                           "(low excitation) in 8 m/s wind", 300.0, 8.0, 120.0, "light",
                           _fw_straight),
}

SCENARIOS: tuple[str, ...] = tuple(_BUILDERS)
#: Scenario vehicle -> the shipped profile its user runs (``synthair run --profile NAME``).
PROFILE_OF = {"vsqp": "vsqp", "quadplane": "quadplane", "fixedwing": "fixedwing"}


def scenario_help() -> str:
    return "\n".join(
        f"  {n:<19} {b[1]} (default {b[2]:g} s, wind {b[3]:g} m/s, {b[5]} turbulence)"
        for n, b in _BUILDERS.items()
    )


def build_scenario(name: str, duration_s: float | None = None, wind_mps: float | None = None,
                   wind_from_deg: float | None = None, turbulence: str | None = None) -> Scenario:
    """The legs of scenario ``name`` for ``duration_s`` (its default if None)."""
    if name not in _BUILDERS:
        raise ValueError(f"unknown scenario {name!r} (choose from {', '.join(SCENARIOS)})")
    veh, desc, d0, w, wfrom, turb, fn = _BUILDERS[name]
    d = d0 if duration_s is None else float(duration_s)
    legs = fn(d)
    return Scenario(
        name=name, vehicle=veh, description=desc, default_duration_s=d,
        wind_mps=w if wind_mps is None else wind_mps,
        wind_from_deg=wfrom if wind_from_deg is None else wind_from_deg,
        turbulence=turb if turbulence is None else turbulence,
        legs=legs, rail_start=veh == "fixedwing",
        heading_deg=300.0 if veh == "fixedwing" else 0.0,
    )
