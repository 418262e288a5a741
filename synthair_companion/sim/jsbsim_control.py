"""Autopilot and flight plans of the JSBSim flights, on JSBSim's normalised controls.

Autopilot (50 Hz, on the true state, commands held over a frame):

* bank: ``aileron = a_trim + 1.2 (phi_c - phi) - 0.25 p + 0.25 int(phi_c - phi)``;
* coordination: ``rudder = r_trim - 1.5 beta - 0.5 int(beta)``;
* altitude: ``hdot_c = clip(0.25 (h_c - h), +-2.5 m/s)``, pitch command
  ``theta_c = theta_trim + 0.08 (hdot_c - hdot) + 0.02 int(hdot_c - hdot)`` (rad),
  ``elevator = e_trim - 4 (theta_c - theta) + 1.0 q - 1.0 int(theta_c - theta)`` (this
  also damps the c172x's 19 s phugoid, which weaker gains leave as a limit cycle);
* airspeed: ``throttle = t_trim + 0.08 (V_c - V) + 0.03 int(V_c - V)`` (0..1; a
  low-pass on V only adds a throttle limit cycle);
* guidance: ``loiter`` holds a constant bank (circles in the air mass, drifting
  with the wind: the excitation the kinematic estimator needs); ``straight`` follows
  long straight lines, ``chi_c = chi_line - 60 deg (2 / pi) atan(e / 150 m)`` (``e``
  the cross-track error, right positive), ``phi_c = clip(1.0 (chi_c - chi), +-30
  deg)`` on the ground course ``chi``, and after each 4 km leg turns 180 deg onto
  the parallel line ``2 R`` to the right (``R = V^2 / (g tan 30 deg)``): a racetrack
  fixed over the ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from synthair_companion.sim.config import G0
from synthair_companion.sim.control import clip, wrap_pi
from synthair_companion.sim.jsbsim_scenarios import JsbsimScenario


@dataclass
class Pid:
    """``u = kp e + ki int(e) (- kd rate)`` with the integrator clamped to ``+-i_lim``
    (in output units)."""

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    i_lim: float = 1.0
    i: float = 0.0

    def update(self, err: float, dt: float, rate: float = 0.0) -> float:
        self.i = clip(self.i + self.ki * err * dt, -self.i_lim, self.i_lim)
        return self.kp * err + self.i - self.kd * rate


@dataclass
class FlightCommand:
    bank_rad: float
    alt_agl_m: float
    airspeed_mps: float


@dataclass
class Controls:
    aileron: float
    elevator: float
    rudder: float
    throttle: float


class JsbsimAutopilot:
    """Bank / altitude / airspeed hold on JSBSim's normalised controls (module
    docstring for the laws). ``trim`` holds the trimmed control positions and pitch."""

    def __init__(self, trim: Controls, theta_trim: float):
        self.trim = trim
        self.theta_trim = theta_trim
        self.bank = Pid(1.2, 0.25, 0.25, i_lim=0.3)
        self.beta = Pid(1.5, 0.5, 0.0, i_lim=0.3)
        self.climb = Pid(0.08, 0.02, 0.0, i_lim=math.radians(8.0))
        self.pitch = Pid(4.0, 1.0, 1.0, i_lim=0.4)
        self.speed = Pid(0.08, 0.03, 0.0, i_lim=0.4)

    def update(self, cmd: FlightCommand, phi: float, theta: float, p: float, q: float,
               beta: float, h: float, hdot: float, va: float, dt: float) -> Controls:
        tr = self.trim
        ail = tr.aileron + self.bank.update(cmd.bank_rad - phi, dt, p)
        rud = tr.rudder + self.beta.update(-beta, dt)
        hdot_c = clip(0.25 * (cmd.alt_agl_m - h), -2.5, 2.5)
        theta_c = self.theta_trim + self.climb.update(hdot_c - hdot, dt)
        theta_c = clip(theta_c, math.radians(-10.0), math.radians(15.0))
        # Elevator + pitches nose down: the pitch loop's output enters with a minus.
        ele = tr.elevator - self.pitch.update(theta_c - theta, dt, q)
        thr = tr.throttle + self.speed.update(cmd.airspeed_mps - va, dt)
        return Controls(clip(ail, -1.0, 1.0), clip(ele, -1.0, 1.0), clip(rud, -1.0, 1.0),
                        clip(thr, 0.0, 1.0))


class LoiterPlan:
    """Constant-bank circles in the air mass."""

    mode_name = "LOITER"

    def __init__(self, sc: JsbsimScenario):
        self.cmd = FlightCommand(math.radians(sc.bank_deg), sc.alt_agl_m, sc.airspeed_mps)

    def command(self, t: float, pn: float, pe: float, vn: float, ve: float) -> FlightCommand:
        return self.cmd


class StraightPlan:
    """Racetrack: straight lines of ``leg_m`` joined by right-hand 180 deg turns onto
    the parallel line ``2 R`` to the right (fixed in space: the legs do not drift
    with the wind)."""

    mode_name = "AUTO"
    max_bank = math.radians(30.0)
    approach = math.radians(60.0)
    xt_scale_m = 150.0

    def __init__(self, sc: JsbsimScenario):
        self.course = math.radians(sc.heading_deg)
        self.origin = (0.0, 0.0)
        self.leg_m = sc.leg_m
        va = sc.airspeed_mps
        self.spacing = 2.0 * va * va / (G0 * math.tan(self.max_bank))
        self.alt, self.va = sc.alt_agl_m, va

    def command(self, t: float, pn: float, pe: float, vn: float, ve: float) -> FlightCommand:
        c = self.course
        dn, de = math.cos(c), math.sin(c)
        rn, re = -de, dn  # right of the course
        xn, xe = pn - self.origin[0], pe - self.origin[1]
        if xn * dn + xe * de >= self.leg_m:
            # End of the leg: the reversed line starts abeam, 2R to the right.
            self.origin = (self.origin[0] + self.leg_m * dn + self.spacing * rn,
                           self.origin[1] + self.leg_m * de + self.spacing * re)
            self.course = c = wrap_pi(c + math.pi)
            dn, de, rn, re = -dn, -de, -rn, -re
            xn, xe = pn - self.origin[0], pe - self.origin[1]
        e = xn * rn + xe * re  # cross-track error, right of the line > 0
        chi_c = c - self.approach * (2.0 / math.pi) * math.atan(e / self.xt_scale_m)
        chi = math.atan2(ve, vn)
        bank = clip(1.0 * wrap_pi(chi_c - chi), -self.max_bank, self.max_bank)
        return FlightCommand(bank, self.alt, self.va)
