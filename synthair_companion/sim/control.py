"""The simulator's autopilot: a velocity loop and an inversion of the *nominal* force
model into attitude and actuator commands.

The autopilot knows only the nominal coefficients (the profile's), the truth flies
with perturbed ones (``sim/vehicles.py``), so commands never match the truth exactly
and the velocity loop's integrator does the rest, as on a real vehicle.

Desired specific force (NED): ``f = a_des - g``, ``g = (0, 0, 9.80665)`` m/s^2, with
``a_des = a_ff + Kv (v_des - v) + Ki int(v_des - v)`` (limited).

VTOL mode (hover and transition; multirotor thrust ``T_h`` along -z, propeller
``T_p`` along +x, aerodynamic specific force ``a_aero`` of the current state). In the
heading frame (``f_h = Rz(-psi) f``) the body specific force is
``Rx(phi)^T Ry(theta)^T f_h``, so with ``g = Ry(theta)^T f_h``:

    x:  T_p / m = g1 - ax_aero,   g1 = cos(theta) f1 - sin(theta) f3
    y:  cos(phi) g2 + sin(phi) g3 = ay_aero                      -> phi
    z:  T_h / m = az_aero - (-sin(phi) g2 + cos(phi) g3)

With a pitch hold (transition) theta is given and T_p follows; without it (hover) or
when T_p would be negative (braking), T_p = 0 and theta solves the x equation.

Fixed-wing mode: wind axes from the (filtered) air velocity ``x_w`` and the required
lift direction (the part of ``f`` normal to ``x_w``); alpha solves the nominal lift
equation, the propeller thrust the along-flow equation, and the attitude is
``R_Eb = [x_w y_w z_w] C_bw(alpha, beta)^T`` with the sideslip ``beta`` of the turn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from synthair_companion.sim.vehicles import VehicleSpec

G0 = 9.80665
#: Fixed-wing attitude lead [s]: the air-velocity filter (0.3 s) plus the attitude
#: response lag (2 zeta / omega_n = 0.21 s), see engine.Simulation.
FW_LEAD_S = 0.5


@dataclass(slots=True)
class Command:
    """What guidance asks of the autopilot at one step (SI, NED)."""

    mode: str  # "ground" | "vtol" | "fw" | "rail"
    phase: str = "hover"  # truth label: hover | transition | forward
    v_des: tuple[float, float, float] = (0.0, 0.0, 0.0)
    a_ff: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: VTOL heading [rad]; None: keep the current heading.
    psi_cmd: float | None = None
    #: VTOL pitch hold [rad] (transition with the propeller); None: pitch-free hover.
    pitch_hold: float | None = None
    #: Fixed-wing airspeed command [m/s].
    va_cmd: float = 0.0
    #: Skew command [rad]; None: the vehicle's airspeed schedule.
    skew_cmd: float | None = None
    motors_on: bool = True
    #: Propeller at idle (back-transition): the pitch hold is kept without thrust.
    prop_off: bool = False
    #: Catapult acceleration along the heading [m/s^2] (mode "rail").
    rail_accel: float = 0.0


@dataclass(slots=True)
class Actuation:
    roll: float
    pitch: float
    yaw: float
    hover_rpm: float
    prop_rpm: float
    skew: float
    sideslip: float = 0.0


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


def euler_from_dcm(r: tuple[float, ...]) -> tuple[float, float, float]:
    """ZYX Euler (roll, pitch, yaw) from a row-major R_Eb."""
    pitch = -math.asin(clip(r[6], -1.0, 1.0))
    return math.atan2(r[7], r[8]), pitch, math.atan2(r[3], r[0])


def dcm(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """Row-major R_Eb (body FRD -> NED), as core.frames.dcm_body_to_ned."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy,
        cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy,
        -sp, sr * cp, cr * cp,
    )


def groundspeed_for(dn: float, de: float, va: float, wn: float, we: float) -> float:
    """Ground speed along the unit direction (dn, de) that gives airspeed ``va`` in the
    horizontal wind (wn, we): |V d - w| = va (the wind triangle)."""
    dw = dn * wn + de * we
    disc = va * va - (wn * wn + we * we) + dw * dw
    return max(dw + math.sqrt(max(disc, 0.0)), 1.0)


class Autopilot:
    """Velocity loop + force-model inversion for one vehicle (nominal model)."""

    def __init__(self, spec: VehicleSpec, nominal):
        self.spec = spec
        self.nom = nominal  # vehicles.ForceParams
        self.m = spec.mass_kg
        self.integ = [0.0, 0.0, 0.0]
        self.va_integ = 0.0
        self._mode = "ground"
        self._fw_last_alpha = 0.05
        #: Slowly varying sideslip offset [rad] set by the simulator (trim asymmetry).
        self.beta_offset = 0.0
        #: Sideslip per radian of bank in turns [rad/rad] (0 disables it).
        self.sideslip_per_bank = spec.sideslip_per_bank

    def reset_integrators(self) -> None:
        self.integ = [0.0, 0.0, 0.0]
        self.va_integ = 0.0

    # ------------------------------------------------------------------ loops
    def _accel(self, cmd: Command, v: tuple[float, float, float], dt: float, fw: bool
               ) -> list[float]:
        """a_des = a_ff + Kv e + Ki int(e), horizontal magnitude and vertical limited;
        the integrators stop while their axis saturates (anti-windup). A fixed wing
        integrates only the vertical axis (it absorbs the lift-model error); its
        horizontal demand is a course change, not a trim."""
        kv_h, kv_v = (0.9, 1.2) if fw else (1.4, 1.6)
        ki_h, ki_v = (0.0, 0.35) if fw else (0.4, 0.4)
        imax = 10.0
        e = [cmd.v_des[i] - v[i] for i in range(3)]
        a = [cmd.a_ff[0] + kv_h * e[0] + ki_h * self.integ[0],
             cmd.a_ff[1] + kv_h * e[1] + ki_h * self.integ[1],
             cmd.a_ff[2] + kv_v * e[2] + ki_v * self.integ[2]]
        ah_max = G0 * math.tan(math.radians(self.spec.max_bank_deg)) if fw else 4.0
        ah = math.hypot(a[0], a[1])
        sat_h = ah > ah_max
        if sat_h:
            a[0] *= ah_max / ah
            a[1] *= ah_max / ah
        sat_v = abs(a[2]) > 3.0
        a[2] = clip(a[2], -3.0, 3.0)
        for i in range(3):
            if (i < 2 and sat_h) or (i == 2 and sat_v):
                continue
            self.integ[i] = clip(self.integ[i] + e[i] * dt, -imax, imax)
        return a

    def update(
        self,
        cmd: Command,
        v: tuple[float, float, float],
        air_ned: tuple[float, float, float],
        att: tuple[float, float, float],
        skew: float,
        hover_rpm: float,
        dt: float,
    ) -> Actuation:
        """One control step. ``air_ned``: the air velocity the autopilot believes in
        (NED, m/s); ``att``: current (roll, pitch, yaw); ``skew`` [rad]."""
        spec = self.spec
        if cmd.mode != self._mode:
            self.reset_integrators()
            self._mode = cmd.mode
        va = math.sqrt(air_ned[0] ** 2 + air_ned[1] ** 2 + air_ned[2] ** 2)
        skew_cmd = cmd.skew_cmd if cmd.skew_cmd is not None else spec.skew_schedule_rad(va)
        if cmd.mode == "ground":
            rpm = spec.hover_rpm_idle if cmd.motors_on else 0.0
            return Actuation(0.0, 0.0, cmd.psi_cmd if cmd.psi_cmd is not None else att[2],
                             rpm, 0.0, skew_cmd)
        if cmd.mode == "rail":
            return Actuation(0.0, math.radians(8.0), att[2], 0.0, spec.prop_rpm_max, skew_cmd)
        if cmd.mode == "fw":
            return self._fixed_wing(cmd, v, air_ned, va, skew, dt, skew_cmd)
        return self._vtol(cmd, v, air_ned, att, skew, hover_rpm, dt, skew_cmd)

    # ------------------------------------------------------------------ VTOL
    def _vtol(self, cmd, v, air_ned, att, skew, hover_rpm, dt, skew_cmd) -> Actuation:
        spec, nom, m = self.spec, self.nom, self.m
        a = self._accel(cmd, v, dt, fw=False)
        fn, fe, fd = a[0], a[1], a[2] - G0
        psi = cmd.psi_cmd if cmd.psi_cmd is not None else att[2]
        cps, sps = math.cos(psi), math.sin(psi)
        f1 = cps * fn + sps * fe
        f2 = -sps * fn + cps * fe
        f3 = fd
        # Nominal aerodynamic specific force at the current attitude and air velocity.
        r = dcm(*att)
        u = r[0] * air_ned[0] + r[3] * air_ned[1] + r[6] * air_ned[2]
        vb = r[1] * air_ned[0] + r[4] * air_ned[1] + r[7] * air_ned[2]
        w = r[2] * air_ned[0] + r[5] * air_ned[1] + r[8] * air_ned[2]
        ax, ay, az = nom.airframe(u, vb, w, skew)
        hx, hy = nom.hover_drag(u, vb, hover_rpm, rpm_proportional=False)
        ax, ay, az = (ax + hx) / m, (ay + hy) / m, az / m
        tilt = math.radians(spec.max_tilt_deg)
        tp = 0.0
        theta = None
        if cmd.pitch_hold is not None:
            th = cmd.pitch_hold
            tp = math.cos(th) * f1 - math.sin(th) * f3 - ax
            if cmd.prop_off:
                theta, tp = th, 0.0
            elif tp > 0.0:
                theta = th
            else:
                tp = 0.0
        if theta is None:
            rho = math.hypot(f1, f3)
            delta = math.atan2(f3, f1)
            theta = -math.acos(clip(ax / rho, -1.0, 1.0)) - delta
            theta = wrap_pi(theta)
        theta = clip(theta, -tilt, tilt)
        g3 = math.sin(theta) * f1 + math.cos(theta) * f3
        rho2 = math.hypot(f2, g3)
        beta2 = math.atan2(f2, g3)
        phi = wrap_pi(math.pi - math.asin(clip(ay / rho2, -1.0, 1.0)) - beta2)
        phi = clip(phi, -tilt, tilt)
        z = -math.sin(phi) * f2 + math.cos(phi) * g3
        th_n = m * (az - z)
        hover = nom.hover_rpm_for(th_n, spec.hover_rpm_max) if spec.has_hover else 0.0
        if spec.has_hover:
            hover = max(hover, spec.hover_rpm_idle)
        prop = nom.prop_rpm_for(m * tp, u, spec.prop_rpm_max)
        return Actuation(phi, theta, psi, hover, prop, skew_cmd)

    # ------------------------------------------------------------------ fixed wing
    def _fixed_wing(self, cmd, v, air_ned, va, skew, dt, skew_cmd) -> Actuation:
        spec, nom, m = self.spec, self.nom, self.m
        a = self._accel(cmd, v, dt, fw=True)
        # The air velocity the attitude is built on is predicted FW_LEAD_S ahead with
        # the demanded acceleration: that is the lag of the autopilot's air-velocity
        # filter plus the attitude response, which would otherwise cost several
        # degrees of angle of attack (and lift) in a steady turn.
        lead = FW_LEAD_S
        pa = (air_ned[0] + a[0] * lead, air_ned[1] + a[1] * lead, air_ned[2] + a[2] * lead)
        va = max(math.sqrt(pa[0] ** 2 + pa[1] ** 2 + pa[2] ** 2), 3.0)
        xn, xe, xd = pa[0] / va, pa[1] / va, pa[2] / va
        # Airspeed loop replaces the along-flow part of the velocity loop (TECS-like).
        e_va = cmd.va_cmd - va
        self.va_integ = clip(self.va_integ + e_va * dt, -10.0, 10.0)
        a_par_cmd = clip(0.6 * e_va + 0.08 * self.va_integ, -3.0, 2.5)
        a_par = a[0] * xn + a[1] * xe + a[2] * xd
        k = a_par_cmd - a_par
        fn, fe, fd = a[0] + k * xn, a[1] + k * xe, a[2] + k * xd - G0
        f_par = fn * xn + fe * xe + fd * xd
        pn, pe, pd = fn - f_par * xn, fe - f_par * xe, fd - f_par * xd
        lift = math.sqrt(pn * pn + pe * pe + pd * pd)
        if lift < 1e-6:
            pn, pe, pd, lift = 0.0, 0.0, -1e-6, 1e-6
        # z_w = -lift direction; y_w = z_w x x_w
        zn, ze, zd = -pn / lift, -pe / lift, -pd / lift
        yn = ze * xd - zd * xe
        ye = zd * xn - zn * xd
        yd = zn * xe - ze * xn
        # alpha from Va^2 Cz(alpha) sz = m (f_par sin a - L cos a)  (nominal wing z)
        s = math.sin(skew)
        kz = nom.wing_kz
        sz = s * s + kz[3]
        al = self._fw_last_alpha
        q = va * va * max(sz, 1e-3)
        for _i in range(3):
            target = m * (f_par * math.sin(al) - lift * math.cos(al)) / q
            if abs(kz[1]) > 1e-9:
                al = (target - kz[0] - kz[2] * al * al) / kz[1]
            al = clip(al, math.radians(-6.0), math.radians(13.0))
        self._fw_last_alpha = al
        # Sideslip in turns (adverse yaw, not modelled by the estimator): proportional
        # to the bank of the wind axes, atan2(y_w,d, z_w,d), plus a slow offset.
        bank = math.atan2(yd, zd)
        beta = self.sideslip_per_bank * bank + self.beta_offset
        ca, sa = math.cos(al), math.sin(al)
        cb, sb = math.cos(beta), math.sin(beta)
        u = va * ca * cb
        w = va * sa * cb
        vb = va * sb
        fx, _fy, fz = nom.airframe(u, vb, w, skew)
        x_req = (m * f_par - fz * sa) / ca
        thrust = x_req - fx
        prop = nom.prop_rpm_for(thrust, u, spec.prop_rpm_max)
        # R_Eb columns: body axes = W C_bw^T, C_bw rows:
        # [ca cb, -ca sb, -sa], [sb, cb, 0], [sa cb, -sa sb, ca]
        c = ((ca * cb, -ca * sb, -sa), (sb, cb, 0.0), (sa * cb, -sa * sb, ca))
        wcol = ((xn, yn, zn), (xe, ye, ze), (xd, yd, zd))  # rows of W (NED comps)
        r = tuple(
            sum(wcol[i][k] * c[j][k] for k in range(3)) for i in range(3) for j in range(3)
        )
        roll, pitch, yaw = euler_from_dcm(r)
        return Actuation(roll, pitch, yaw, 0.0, prop, skew_cmd, beta)
