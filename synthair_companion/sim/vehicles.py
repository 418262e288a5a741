"""Simulated vehicles: nominal force models, the perturbed truth, and what the
simulator's autopilot needs to fly them.

The nominal coefficients are those of a vehicle profile (``config/vsqp.toml`` for the
VSQP; the quadplane and fixed-wing profiles are defined here, see
:func:`nominal_profile`). The truth force model uses the same component equations
(paper Section IV, Eq. 7-29 as in ``models/force_model.py``), with

* every coefficient multiplied by ``1 + U(-p, p)`` (default p = 0.15, seeded),
* hover-rotor drag proportional to the rotor speed, ``F = K u RPM / 4000`` (paper
  Section IV.B: rotor drag ~ RPM x airspeed; the model's constant K is the 4000 RPM
  fit and switches on at 2500 RPM),
* thrust from the inflow-lagged rotor speed of each motor: ``F_z = K_z mean_i(RPM_i^2)``
  with ``RPM_i`` differing between motors (attitude control), while the model uses
  ``K_z mean(RPM)^2`` from the reported speeds,

and the simulator adds sideslip in turns, rotor vibration on the IMU, IMU bias and
attitude-estimate error (``sim/sensors.py``). None of these are known to the
estimator, so accuracy numbers measured on simulated flights mean something.

Units: N, kg, m/s, rad, RPM. Body axes FRD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from synthair_companion.settings.profile import (
    ModelSection,
    Profile,
    load_profile,
    profile_from_dict,
)

#: Rotor speed at which the paper's hover-drag coefficient was identified [RPM].
ROTOR_DRAG_REF_RPM = 4000.0


@dataclass(frozen=True, slots=True)
class ForceParams:
    """Plain-float copy of a profile's ``[model]`` section (fast to evaluate)."""

    fus_kx: float = 0.0
    fus_ky_beta: float = 0.0
    fus_ky_v: float = 0.0
    has_hover: bool = False
    hov_kx: float = 0.0
    hov_ky: float = 0.0
    hov_kz: float = 0.0
    hov_min_rpm: float = 2500.0
    has_prop: bool = False
    prop_k1: float = 0.0
    prop_k2: float = 0.0
    prop_k3: float = 0.0
    prop_min_rpm: float = 500.0
    has_wing: bool = False
    wing_kx: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    wing_kz: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    wing_ky: float = 0.0
    alpha_limit_rad: float = math.radians(15.0)

    @classmethod
    def from_model(cls, m: ModelSection) -> ForceParams:
        kw: dict = {"alpha_limit_rad": math.radians(m.alpha_limit_deg)}
        if m.fuselage is not None:
            kw.update(fus_kx=m.fuselage.kx, fus_ky_beta=m.fuselage.ky_beta,
                      fus_ky_v=m.fuselage.ky_v)
        if m.hover is not None:
            kw.update(has_hover=True, hov_kx=m.hover.kx, hov_ky=m.hover.ky, hov_kz=m.hover.kz,
                      hov_min_rpm=m.hover.min_rpm)
        if m.propeller is not None:
            kw.update(has_prop=True, prop_k1=m.propeller.k1, prop_k2=m.propeller.k2,
                      prop_k3=m.propeller.k3, prop_min_rpm=m.propeller.min_rpm)
        if m.wing is not None:
            kw.update(has_wing=True, wing_kx=tuple(m.wing.kx), wing_kz=tuple(m.wing.kz),
                      wing_ky=m.wing.ky)
        return cls(**kw)

    # ------------------------------------------------------------------ components
    def flow_angles(self, u: float, v: float, w: float) -> tuple[float, float, float]:
        """(Va^2, alpha, beta) as in ``models/force_model.py`` (alpha clamped,
        beta = asin(v/Va))."""
        va2 = u * u + v * v + w * w
        if u * u + w * w > 0.25:
            a = math.atan2(w, u)
            lim = self.alpha_limit_rad
            a = lim if a > lim else (-lim if a < -lim else a)
        else:
            a = 0.0
        if va2 > 0.25:
            s = v / math.sqrt(va2)
            b = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
        else:
            b = 0.0
        return va2, a, b

    def airframe(
        self, u: float, v: float, w: float, skew_rad: float
    ) -> tuple[float, float, float]:
        """Fuselage (Eq. 7, 9) + wing (Eq. 27-29) force [N], body FRD."""
        va2, a, b = self.flow_angles(u, v, w)
        uu = u * abs(u)
        fx = self.fus_kx * uu
        fy = self.fus_ky_beta * b * va2 + self.fus_ky_v * v * abs(v)
        fz = 0.0
        if self.has_wing:
            s = math.sin(skew_rad)
            s2 = s * s
            kx, kz = self.wing_kx, self.wing_kz
            fx += uu * (kx[0] + kx[1] * a + kx[2] * a * a) * (s2 + kx[3])
            fz += va2 * (kz[0] + kz[1] * a + kz[2] * a * a) * (s2 + kz[3])
            c = math.cos(skew_rad)
            fy += self.wing_ky * c * c * s * uu
        return fx, fy, fz

    def hover_drag(
        self, u: float, v: float, rpm_mean: float, rpm_proportional: bool
    ) -> tuple[float, float]:
        """Hover-rotor drag [N] (Eq. 15-16). ``rpm_proportional``: the truth's
        RPM-scaled drag instead of the model's switch at ``hov_min_rpm``."""
        if not self.has_hover:
            return 0.0, 0.0
        if rpm_proportional:
            k = rpm_mean / ROTOR_DRAG_REF_RPM
            return self.hov_kx * u * k, self.hov_ky * v * k
        if rpm_mean < self.hov_min_rpm:
            return 0.0, 0.0
        return self.hov_kx * u, self.hov_ky * v

    def hover_thrust(self, rpm_sq_mean: float) -> float:
        """Hover thrust F_z [N] (Eq. 14, negative = up) from the mean squared rotor speed."""
        return self.hov_kz * rpm_sq_mean if self.has_hover else 0.0

    def prop_thrust(self, rpm: float, u: float) -> float:
        """Pusher / tractor thrust along body x [N] (Eq. 13)."""
        if not self.has_prop or rpm < self.prop_min_rpm:
            return 0.0
        return self.prop_k1 * rpm * rpm + self.prop_k2 * rpm * u + self.prop_k3 * u

    def prop_rpm_for(self, thrust_n: float, u: float, rpm_max: float) -> float:
        """Propeller speed [RPM] giving ``thrust_n`` at forward air speed ``u``
        (inverse of Eq. 13, clamped to [0, rpm_max]; 0 when less than idle is needed)."""
        if not self.has_prop or thrust_n <= 0.0:
            return 0.0
        a, b, c = self.prop_k1, self.prop_k2 * u, self.prop_k3 * u - thrust_n
        disc = b * b - 4.0 * a * c
        if disc < 0.0:
            return rpm_max
        r = (-b + math.sqrt(disc)) / (2.0 * a)
        if r < self.prop_min_rpm:
            return 0.0
        return min(r, rpm_max)

    def hover_rpm_for(self, thrust_n: float, rpm_max: float) -> float:
        """Hover rotor speed [RPM] for total thrust ``thrust_n`` (inverse of Eq. 14)."""
        if not self.has_hover or thrust_n <= 0.0:
            return 0.0
        return min(math.sqrt(thrust_n / -self.hov_kz), rpm_max)

    def model_force(
        self, u: float, v: float, w: float, pusher_rpm: float, hover_rpm: float, skew_rad: float
    ) -> tuple[float, float, float]:
        """The estimator's force model exactly (ForceModel.specific_force * mass) [N]."""
        fx, fy, fz = self.airframe(u, v, w, skew_rad)
        hx, hy = self.hover_drag(u, v, hover_rpm, rpm_proportional=False)
        return (
            fx + hx + self.prop_thrust(pusher_rpm, u),
            fy + hy,
            fz + self.hover_thrust(hover_rpm * hover_rpm),
        )


#: How the truth's model is perturbed (``perturb_model``).
PERTURB_BY = ("coefficient", "term")
#: The force terms of each model component, in draw order: each a list of its
#: coefficients, (field, index into a list field or None).
_FORCE_TERMS: dict[str, list[list[tuple[str, int | None]]]] = {
    "fuselage": [[("kx", None)], [("ky_beta", None), ("ky_v", None)]],
    "hover": [[("kx", None), ("ky", None)], [("kz", None)]],  # rotor drag x/y; thrust
    "propeller": [[("k1", None), ("k2", None), ("k3", None)]],
    # wing x and z: the polynomial in alpha (K0-K2), then the skew offset K3; wing y
    "wing": [[("kx", 0), ("kx", 1), ("kx", 2)], [("kx", 3)],
             [("kz", 0), ("kz", 1), ("kz", 2)], [("kz", 3)], [("ky", None)]],
}


def perturb_model(model: ModelSection, fraction: float, rng: np.random.Generator,
                  by: str = "coefficient") -> ModelSection:
    """A copy of ``model`` with its force coefficients multiplied by 1 + U(-f, f)
    (thresholds such as min_rpm and the alpha limit are kept).

    ``by="coefficient"`` (the default): every coefficient its own factor. Where a force
    is a small difference of large terms that is far more than f of the force: the
    VSQP pusher's cruise thrust K1 RPM^2 + K2 RPM u + K3 u is 36.0 - 8.3 - 4.4 = 23.3 N,
    so 15 % of K1 alone is 23 % of it. ``by="term"``: one factor per force term of the
    model (``_FORCE_TERMS``: the pusher's thrust K1-K3 together, the wing's polynomial
    K0-K2 together, ...), so no term is more than f wrong at any operating point. Both
    draw from ``rng`` in ``_FORCE_TERMS`` order; the two give different truths for one
    seed."""
    if by not in PERTURB_BY:
        raise ValueError(f"perturb by {by!r}: choose from {', '.join(PERTURB_BY)}")

    def f() -> float:
        return 1.0 + float(rng.uniform(-fraction, fraction)) if fraction > 0 else 1.0

    upd: dict = {}
    for comp, terms in _FORCE_TERMS.items():
        sec = getattr(model, comp)
        if sec is None:
            continue
        vals = {name: list(getattr(sec, name)) if i is not None else getattr(sec, name)
                for term in terms for name, i in term}
        for term in terms:
            shared = f() if by == "term" else None
            for name, i in term:
                g = shared if shared is not None else f()
                if i is None:
                    vals[name] = vals[name] * g
                else:
                    vals[name][i] = vals[name][i] * g
        upd[comp] = sec.model_copy(update=vals)
    return model.model_copy(update=upd)


# ---------------------------------------------------------------------- vehicles
_QUADPLANE = {
    "default_estimator": "force-model",
    "vehicle": {"name": "quadplane", "kind": "quadplane", "mass_kg": 8.0},
    "inputs": {
        "hover_rpm": {"message": "ESC_TELEMETRY", "indices": [0, 1, 2, 3]},
        "pusher_rpm": {"message": "ESC_TELEMETRY", "indices": [4]},
        "skew_deg": {"message": "FIXED", "value": 90.0},
    },
    "model": {
        # Simulator's own quadplane (8 kg, 2.2 m span, 0.9 m^2 wing, 4 lift rotors and
        # a pusher): CL0 0.15, CLa 4.8/rad, CD0 0.03, k 0.05; 0.5 rho S = 0.551 kg/m.
        "fuselage": {"kx": -0.030, "ky_beta": -0.25},
        "hover": {"kx": -0.9, "ky": -0.9, "kz": -3.9e-6, "min_rpm": 2500.0},
        "propeller": {"k1": 5.2e-7, "k2": -6.0e-5, "k3": -0.30, "min_rpm": 500.0},
        "wing": {"kx": [-0.0168, 0.0287, 2.0, 0.0], "kz": [-0.0827, -2.646, 0.0, 0.0],
                 "ky": 0.0},
    },
    "filter": {"az_skew_schedule": False},
}

_FIXEDWING = {
    "default_estimator": "force-model",
    "vehicle": {"name": "fixedwing", "kind": "fixedwing", "mass_kg": 3.5},
    "inputs": {
        "pusher_rpm": {"message": "ESC_TELEMETRY", "indices": [0]},
        "skew_deg": {"message": "FIXED", "value": 90.0},
    },
    "model": {
        # Simulator's own small fixed wing (3.5 kg, 0.5 m^2 wing, tractor propeller):
        # CL0 0.1, CLa 4.8/rad, CD0 0.03, k 0.05; 0.5 rho S = 0.306 kg/m.
        "fuselage": {"kx": -0.005, "ky_beta": -0.05},
        "propeller": {"k1": 1.56e-7, "k2": -2.5e-5, "k3": -0.05, "min_rpm": 500.0},
        "wing": {"kx": [-0.00934, 0.0159, 1.117, 0.0], "kz": [-0.0306, -1.47, 0.0, 0.0],
                 "ky": 0.0},
    },
    "filter": {"az_skew_schedule": False},
}


def nominal_profile(kind: str) -> Profile:
    """The profile the simulator's nominal model comes from: the shipped ``vsqp``
    profile, or the quadplane / fixed-wing definitions above (to ship as
    ``config/quadplane.toml`` / ``config/fixedwing.toml`` so the estimator and the
    simulator agree)."""
    if kind == "vsqp":
        return load_profile("vsqp")
    if kind == "quadplane":
        return profile_from_dict(_QUADPLANE, "sim:quadplane")
    if kind == "fixedwing":
        return profile_from_dict(_FIXEDWING, "sim:fixedwing")
    raise ValueError(f"unknown vehicle {kind!r} (vsqp, quadplane, fixedwing)")


@dataclass(frozen=True)
class VehicleSpec:
    """What the simulator's autopilot, actuators and telemetry need to know."""

    kind: str
    profile: Profile
    #: MAV_TYPE reported in HEARTBEAT.
    mav_type: int
    has_hover: bool
    has_skew_actuator: bool
    hover_rpm_idle: float = 0.0
    hover_rpm_max: float = 6500.0
    prop_rpm_max: float = 11000.0
    #: Rotor speed time constants [s]: ESC/motor response and the (unreported) inflow
    #: lag between rotor speed and thrust ("thrust lag").
    tau_hover_motor_s: float = 0.06
    tau_prop_motor_s: float = 0.12
    tau_inflow_s: float = 0.08
    cruise_mps: float = 18.0
    #: Airspeed above which the wing carries the vehicle (end of transition) [m/s].
    fw_min_mps: float = 17.5
    #: Airspeed below which a back-transition is complete [m/s].
    hover_max_mps: float = 4.0
    max_bank_deg: float = 30.0
    max_tilt_deg: float = 20.0
    #: Pitch held during a forward transition [deg].
    transition_pitch_deg: float = 3.0
    #: Skew schedule (VSQP): 0 deg below ``skew_v0``, 90 deg above ``skew_v1`` [m/s].
    skew_v0_mps: float = 5.0
    skew_v1_mps: float = 14.0
    skew_rate_dps: float = 30.0
    #: IMU vibration [m/s^2 rms] at the reference rotor speeds (hover 4000 RPM,
    #: propeller 8000 RPM), per axis; scales with (RPM / ref)^2.
    vib_hover: tuple[float, float, float] = (0.35, 0.35, 0.6)
    vib_prop: tuple[float, float, float] = (0.12, 0.06, 0.10)
    gnss_rate_hz: float = 10.0
    #: Sideslip per radian of bank in turns (adverse yaw) [rad/rad].
    sideslip_per_bank: float = -0.10
    #: Hover-frame geometry for the per-motor split: x, y of motors 1-4 [m] (FRD).
    motor_xy: tuple[tuple[float, float], ...] = field(
        default=((0.35, 0.35), (-0.35, -0.35), (0.35, -0.35), (-0.35, 0.35))
    )

    @property
    def mass_kg(self) -> float:
        return self.profile.vehicle.mass_kg

    def skew_schedule_rad(self, airspeed_mps: float) -> float:
        """Scheduled wing skew [rad] for an airspeed (VSQP); pi/2 without a skew actuator."""
        if not self.has_skew_actuator:
            return math.pi / 2
        f = (airspeed_mps - self.skew_v0_mps) / (self.skew_v1_mps - self.skew_v0_mps)
        return math.pi / 2 * min(max(f, 0.0), 1.0)


def vehicle_spec(kind: str) -> VehicleSpec:
    from synthair_companion.mavlink.dialect import mavlink as m

    prof = nominal_profile(kind)
    if kind == "vsqp":
        return VehicleSpec(kind, prof, m.MAV_TYPE_VTOL_QUADROTOR, True, True,
                           hover_rpm_idle=1200.0, cruise_mps=18.0, fw_min_mps=17.5)
    if kind == "quadplane":
        return VehicleSpec(kind, prof, m.MAV_TYPE_VTOL_QUADROTOR, True, False,
                           hover_rpm_idle=1200.0, cruise_mps=22.0, fw_min_mps=17.0,
                           transition_pitch_deg=4.0, hover_rpm_max=7000.0,
                           vib_hover=(0.3, 0.3, 0.5))
    if kind == "fixedwing":
        return VehicleSpec(kind, prof, m.MAV_TYPE_FIXED_WING, False, False,
                           cruise_mps=20.0, fw_min_mps=12.0, prop_rpm_max=12000.0,
                           vib_prop=(0.15, 0.08, 0.15), gnss_rate_hz=5.0,
                           sideslip_per_bank=-0.06)
    raise ValueError(f"unknown vehicle {kind!r}")
