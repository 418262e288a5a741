"""The simulation loop: point mass + attitude, truth forces, sensors, telemetry.

The dynamics are here; what a step outputs (truth row, sensor readings, telemetry) is
``engine_outputs``, the configuration and the truth CSV format ``config``.

Translational dynamics (NED, flat earth), integrated with the physics step dt:

    a_imu = F_truth(u, v, w, rotor speeds, skew) / m          (specific force, body FRD)
    dv/dt = R_Eb a_imu + g,  g = (0, 0, 9.80665) m/s^2
    v_{k+1} = v_k + dt (R_Eb,k a_imu,k + g),  p_{k+1} = p_k + dt (v_k + v_{k+1}) / 2

so the IMU's specific force is exactly the truth force over the mass and the ground
velocity is its integral (tested). (u, v, w) = R_Eb^T (v_ground - w_total) is the
body air velocity in the *total* wind (steady + turbulence). The truth CSV's wind
columns are that total wind at the vehicle and ``tas_true_mps = |v_ground - w|``: the
true airspeed the vehicle (and a perfect pitot) experiences, the reference of the
paper's RMS figures (against the pitot). ``SimConfig.truth_wind = "mean"`` writes the
steady wind instead (the convention of the SITL truth files in ``shared/data``, whose
turbulence is not reproducible); alpha and beta follow the same choice.

On the ground (or the launch rail) the vehicle is constrained, ``a = 0`` (rail:
``a = a_rail`` along the heading), and the IMU reads ``R_Eb^T (a - g)``. A touchdown
stops the vehicle within one step (an impulse the IMU sees).

Attitude: each Euler angle follows the autopilot's command as a second-order system
(natural frequency 7 rad/s, damping 0.85); the gyro reads the body rates of the
Euler-angle rates, ``p = phi' - psi' sin(theta)``, ``q = theta' cos(phi) + psi'
sin(phi) cos(theta)``, ``r = -theta' sin(phi) + psi' cos(phi) cos(theta)``.

Rotors: each motor's speed follows its command with a first-order lag; the thrust
comes from a further inflow-lagged speed ("thrust lag"), while ESC telemetry
reports the rotor speed itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np

from synthair_companion.sim import sensors as sens
from synthair_companion.sim.atmosphere import Wind
from synthair_companion.sim.config import G0, WIND_CHANGE_S, SimConfig
from synthair_companion.sim.control import Autopilot, clip, dcm, wrap_pi
from synthair_companion.sim.engine_outputs import SimulationOutputs
from synthair_companion.sim.faults_adapter import make_injector, parse_fault
from synthair_companion.sim.legs import Ctx
from synthair_companion.sim.scenarios import build_scenario
from synthair_companion.sim.telemetry import Snapshot, Telemetry, esc_layout
from synthair_companion.sim.vehicles import ForceParams, perturb_model, vehicle_spec

#: Columns of :attr:`Simulation.record` (full physics rate, when ``record=True``).
RECORD_COLUMNS = (
    "t", "pn", "pe", "pd", "vn", "ve", "vd", "roll", "pitch", "yaw", "p", "q", "r",
    "ax", "ay", "az", "wmn", "wme", "wmd", "wtn", "wte", "wtd", "an", "ae", "ad",
    "tas_true", "tas_inst", "on_ground", "hover_rpm", "prop_rpm", "skew",
)


class Simulation(SimulationOutputs):
    """One simulated flight. Iterate :meth:`steps` for (epoch time, frames); truth
    rows go to ``truth_sink`` (a callable taking a tuple in TRUTH_COLUMNS order)."""

    def __init__(self, cfg: SimConfig, truth_sink: Callable[[tuple], None] | None = None):
        self.cfg = cfg
        self.scenario = build_scenario(cfg.scenario, cfg.duration_s, cfg.wind_mps,
                                       cfg.wind_from_deg, cfg.turbulence)
        self.duration_s = self.scenario.default_duration_s
        self.spec = spec = vehicle_spec(self.scenario.vehicle)
        self.faults = [parse_fault(f) if isinstance(f, str) else f for f in cfg.faults]
        self.injector = make_injector(self.faults, cfg.seed)
        ss = np.random.SeedSequence(int(cfg.seed))
        (r_pert, r_wind, r_imu, r_ahrs, r_gnss, r_pitot, r_esc, r_misc, r_beta,
         r_split) = (np.random.default_rng(s) for s in ss.spawn(10))
        if cfg.airframe_seed is not None:  # the airframe seed's own first stream
            r_pert = np.random.default_rng(np.random.SeedSequence(int(cfg.airframe_seed))
                                           .spawn(1)[0])
        nominal = spec.profile.model
        self.truth_model_section = perturb_model(nominal, cfg.perturbation, r_pert,
                                                 cfg.perturb_by)
        self.truth = ForceParams.from_model(self.truth_model_section)
        self.nominal = ForceParams.from_model(nominal)
        sc = self.scenario
        dt = self.dt = cfg.dt_s
        self.wind = Wind(sc.wind_mps, sc.wind_from_deg, sc.turbulence, r_wind, dt)
        self._wind_change = None
        if cfg.wind_change is not None:  # (t0, the steady wind (n, e) before, after)
            t0, spd, frm = cfg.wind_change
            d0, d1 = math.radians(sc.wind_from_deg), math.radians(frm)
            self._wind_change = (float(t0), (-sc.wind_mps * math.cos(d0),
                                             -sc.wind_mps * math.sin(d0)),
                                 (-spd * math.cos(d1), -spd * math.sin(d1)))
        self.ap = Autopilot(spec, self.nominal)
        ue = cfg.unmodelled_effects
        vib = cfg.has("vibration")
        bias = cfg.has("imu_bias")
        self.imu = sens.Imu(r_imu, 1.0 / dt, spec.vib_hover if vib else (0.0,) * 3,
                            spec.vib_prop if vib else (0.0,) * 3,
                            0.02 if bias else 0.0, 0.002 if bias else 0.0)
        d2r = math.pi / 180.0
        self.ahrs_err = sens.FirstOrder3(r_ahrs, dt, 20.0, (0.3 * d2r, 0.3 * d2r, 1.0 * d2r)
                                         if cfg.has("ahrs_error") else (0.0, 0.0, 0.0))
        self.beta_off = sens.FirstOrder3(r_beta, dt, 30.0,
                                         (1.0 * d2r if cfg.has("sideslip") else 0.0, 0.0, 0.0))
        self.split = sens.FirstOrder3(r_split, dt, 0.5, (0.03, 0.03, 0.03)
                                      if cfg.has("motor_split") else (0.0, 0.0, 0.0))
        self.rotor_drag_rpm = cfg.has("rotor_drag")
        if not cfg.has("sideslip"):
            self.ap.sideslip_per_bank = 0.0
        self.gnss = sens.Gnss(r_gnss, spec.gnss_rate_hz)
        self.nav = sens.NavFilter(dt, self.gnss.latency)
        self._pitot_n = sens.NoiseBlock(r_pitot, 1)
        self._esc_n = sens.NoiseBlock(r_esc, 6)
        self._misc_n = sens.NoiseBlock(r_misc, 2)
        self.ue = ue
        self.esc_pusher, self.esc_hover = esc_layout(spec.profile.inputs)
        has58 = max((self.esc_pusher, *(self.esc_hover if spec.has_hover else ()))) >= 4
        self.telemetry = Telemetry(spec.mav_type, has58, spec.has_skew_actuator, dt)
        self.truth_sink = truth_sink
        if cfg.truth_wind not in ("total", "mean"):
            raise ValueError(f"truth_wind {cfg.truth_wind!r}: 'total' or 'mean'")
        self._truth_total = cfg.truth_wind == "total"
        self.truth_every = max(1, int(round(1.0 / (cfg.truth_rate_hz * dt))))
        self.record: list[tuple] | None = [] if cfg.record else None
        self._init_state()

    # ------------------------------------------------------------------ state
    def _init_state(self) -> None:
        sc = self.scenario
        self.t = 0.0
        self.k = 0
        h0 = 1.5 if sc.rail_start else 0.0
        self.p = [0.0, 0.0, -h0]
        self.v = [0.0, 0.0, 0.0]
        psi = math.radians(sc.heading_deg)
        wm = self.wind.steady(h0)
        if not sc.rail_start and math.hypot(wm[0], wm[1]) > 0.5:
            psi = math.atan2(-wm[1], -wm[0])  # parked nose into the wind
        self.att = [0.0, 0.0, psi]
        self.datt = [0.0, 0.0, 0.0]
        self.gyro = (0.0, 0.0, 0.0)
        self.hover_rpm = [0.0] * 4
        self.hover_thr = [0.0] * 4
        self.prop_rpm = 0.0
        self.prop_thr = 0.0
        self.skew = 0.0 if self.spec.has_skew_actuator else math.pi / 2
        self.on_ground = True
        self.ground_since = 0.0
        self.air_since: float | None = None
        self.air_f = [-wm[0], -wm[1], -wm[2]]
        self.va_inst = math.hypot(wm[0], wm[1])
        self._hover_frac = 1.0
        self.legs = list(sc.legs)
        self.leg_i = 0
        self.legs[0].start(self._ctx())
        self.snap = Snapshot()
        self.snap.extra["epoch"] = self.cfg.t0_epoch
        self.lat0, self.lon0, self.alt0 = sc.home
        self.pitot_period = max(1, int(round(0.05 / self.dt)))  # 20 Hz pitot sampling
        self._last_cmd = None
        self._esc_hold: tuple | None = None
        self.mah = 0.0

    def _change_wind(self, t: float) -> None:
        """The steady wind at ``t`` under ``SimConfig.wind_change``: the vector blended
        from the scenario's to the new one over WIND_CHANGE_S."""
        t0, (n0, e0), (n1, e1) = self._wind_change
        if t < t0:
            return
        k = min(1.0, (t - t0) / WIND_CHANGE_S)
        n, e = n0 + k * (n1 - n0), e0 + k * (e1 - e0)
        self.wind.set_steady(math.hypot(n, e), math.degrees(math.atan2(-e, -n)))
        if k >= 1.0:
            self._wind_change = None

    def _ctx(self) -> Ctx:
        wm = self.wind.steady(-self.p[2])
        air = self.air_f
        return Ctx(t=self.t, p=tuple(self.p), v=tuple(self.v), air=tuple(air),
                   va=math.sqrt(air[0] ** 2 + air[1] ** 2 + air[2] ** 2), wind=wm,
                   skew=self.skew, hover_fraction=self._hover_frac, on_ground=self.on_ground,
                   ground_since=self.ground_since, spec=self.spec, dt=self.dt)

    @property
    def leg(self):
        return self.legs[self.leg_i]

    # ------------------------------------------------------------------ main loop
    def steps(self) -> Iterator[tuple[float, list[bytes]]]:
        """(epoch time, frames sent at that time) for every physics step until the
        scenario's duration."""
        n = int(round(self.duration_s / self.dt))
        t0 = self.cfg.t0_epoch
        while self.k <= n:
            frames = self.step()
            if frames:
                yield t0 + self.t - self.dt, frames

    def step(self) -> list[bytes]:
        """Advance one physics step; returns the frames sent at the step's time."""
        dt, spec, tr = self.dt, self.spec, self.truth
        t = self.t
        m = spec.mass_kg
        p, v, att = self.p, self.v, self.att
        h = -p[2]
        if self._wind_change is not None:
            self._change_wind(t)
        wm = self.wind.steady(h)
        wt = self.wind.step(h, self.va_inst)
        wn, we, wd = wm[0] + wt[0], wm[1] + wt[1], wm[2] + wt[2]
        air_n, air_e, air_d = v[0] - wn, v[1] - we, v[2] - wd
        self.va_inst = math.sqrt(air_n * air_n + air_e * air_e + air_d * air_d)
        # The autopilot's air velocity belief: pitot + its wind estimate, filtered.
        kf = dt / 0.3
        af = self.air_f
        af[0] += kf * (air_n - af[0])
        af[1] += kf * (air_e - af[1])
        af[2] += kf * (air_d - af[2])

        # ---- guidance and control
        ctx = self._ctx()
        while self.leg_i < len(self.legs) - 1 and self.leg.done(ctx):
            self.leg_i += 1
            self.leg.start(ctx)
        leg = self.leg
        cmd = leg.command(ctx)
        if self.ue:
            self.ap.beta_offset = self.beta_off.step()[0]
        act = self.ap.update(cmd, tuple(v), tuple(af), tuple(att), self.skew,
                             sum(self.hover_rpm) * 0.25, dt)
        if spec.has_hover:
            self._hover_frac = (-self.nominal.hov_kz * act.hover_rpm ** 2) / (m * G0)
        else:
            self._hover_frac = 0.0

        # ---- truth forces at the current state
        r = dcm(att[0], att[1], att[2])
        u = r[0] * air_n + r[3] * air_e + r[6] * air_d
        vb = r[1] * air_n + r[4] * air_e + r[7] * air_d
        w = r[2] * air_n + r[5] * air_e + r[8] * air_d
        fx, fy, fz = tr.airframe(u, vb, w, self.skew)
        if tr.has_hover:
            hm = sum(self.hover_rpm) * 0.25
            hx, hy = tr.hover_drag(u, vb, hm, rpm_proportional=self.rotor_drag_rpm)
            fx += hx
            fy += hy
            fz += tr.hover_thrust(sum(x * x for x in self.hover_thr) * 0.25)
        fx += tr.prop_thrust(self.prop_thr, u)
        ax, ay, az = fx / m, fy / m, fz / m
        an = r[0] * ax + r[1] * ay + r[2] * az
        ae = r[3] * ax + r[4] * ay + r[5] * az
        ad = r[6] * ax + r[7] * ay + r[8] * az + G0

        # ---- ground, rail, touchdown
        if self.on_ground:
            if cmd.mode == "vtol" and ad < -0.02:
                self.on_ground = False
                self.air_since = t
                self.ap.reset_integrators()
            elif cmd.mode == "fw":
                self.on_ground = False  # released from the rail
                self.air_since = t
            else:
                if cmd.mode == "rail":
                    an = cmd.rail_accel * math.cos(att[2])
                    ae = cmd.rail_accel * math.sin(att[2])
                else:
                    an = ae = 0.0
                    v[0] = v[1] = v[2] = 0.0
                ad = 0.0
                ax, ay, az = self._specific_from_accel(r, an, ae, ad)
        if not self.on_ground and p[2] + (v[2] + 0.5 * ad * dt) * dt >= 0.0 and v[2] >= -0.5:
            # Touchdown: stopped within this step.
            an, ae, ad = -v[0] / dt, -v[1] / dt, -v[2] / dt
            ax, ay, az = self._specific_from_accel(r, an, ae, ad)
            self.on_ground = True
            self.ground_since = t

        # ---- attitude (second order per Euler angle) and gyro
        if self.on_ground and cmd.mode != "rail":
            tgt = (0.0, 0.0, act.yaw if cmd.mode != "ground" else att[2])
        elif cmd.mode == "rail":
            tgt = (0.0, act.pitch, att[2])
        else:
            tgt = (act.roll, act.pitch, act.yaw)
        att_k = (att[0], att[1], att[2])  # the attitude of this step's forces
        self._attitude_step(tgt, cmd.mode == "fw")
        cr, sr = math.cos(att_k[0]), math.sin(att_k[0])
        cp, sp = math.cos(att_k[1]), math.sin(att_k[1])
        dr, dp, dy = self.datt
        gyro = (dr - dy * sp, dp * cr + dy * sr * cp, -dp * sr + dy * cr * cp)
        self.gyro = gyro

        # ---- truth row
        tas = math.sqrt((v[0] - wm[0]) ** 2 + (v[1] - wm[1]) ** 2 + (v[2] - wm[2]) ** 2)
        if self.k % self.truth_every == 0 and self.truth_sink is not None:
            if self._truth_total:
                self.truth_sink(self._truth_row(t, r, (wn, we, wd), self.va_inst, cmd))
            else:
                self.truth_sink(self._truth_row(t, r, wm, tas, cmd))
        if self.record is not None:
            self.record.append((
                t, p[0], p[1], p[2], v[0], v[1], v[2], *att_k, *gyro,
                ax, ay, az, *wm, *wt, an, ae, ad, tas, self.va_inst, float(self.on_ground),
                sum(self.hover_rpm) * 0.25, self.prop_rpm, self.skew,
            ))

        # ---- sensors and telemetry
        frames = self._sensors_and_telemetry(t, r, att_k, (ax, ay, az), gyro, (u, vb, w), cmd,
                                             leg)

        # ---- integrate
        vn0, ve0, vd0 = v[0], v[1], v[2]
        v[0] += an * dt
        v[1] += ae * dt
        v[2] += ad * dt
        p[0] += 0.5 * (vn0 + v[0]) * dt
        p[1] += 0.5 * (ve0 + v[1]) * dt
        p[2] += 0.5 * (vd0 + v[2]) * dt
        if self.on_ground and cmd.mode != "rail" and p[2] > -0.0 and not self.scenario.rail_start:
            p[2] = 0.0

        # ---- actuators
        self._actuators(act, cmd)
        self.k += 1
        self.t = self.k * dt
        return frames

    @staticmethod
    def _specific_from_accel(r, an: float, ae: float, ad: float) -> tuple[float, float, float]:
        """a_imu = R_Eb^T (a - g)."""
        dz = ad - G0
        return (r[0] * an + r[3] * ae + r[6] * dz,
                r[1] * an + r[4] * ae + r[7] * dz,
                r[2] * an + r[5] * ae + r[8] * dz)

    def _attitude_step(self, tgt, fw: bool) -> None:
        dt = self.dt
        wn = 8.0 if fw else 7.0
        zeta = 0.85
        att, datt = self.att, self.datt
        for i in range(3):
            e = tgt[i] - att[i]
            if i == 2:
                e = wrap_pi(e)
            w_i = wn if i < 2 else wn * 0.6
            acc = w_i * w_i * e - 2.0 * zeta * w_i * datt[i]
            lim = 2.0 if i < 2 else 1.0
            datt[i] = clip(datt[i] + acc * dt, -lim, lim)
            att[i] += datt[i] * dt
        att[2] = wrap_pi(att[2])

    def _actuators(self, act, cmd) -> None:
        dt, spec = self.dt, self.spec
        if spec.has_hover:
            d = self.split.step()
            split = (d[0], d[1], d[2], -(d[0] + d[1] + d[2]))
            km = dt / spec.tau_hover_motor_s
            ki = dt / spec.tau_inflow_s
            for i in range(4):
                c = act.hover_rpm * (1.0 + split[i]) if act.hover_rpm > 0 else 0.0
                self.hover_rpm[i] += km * (c - self.hover_rpm[i])
                self.hover_thr[i] += ki * (self.hover_rpm[i] - self.hover_thr[i])
        prop_cmd = 0.0 if cmd.mode == "ground" else act.prop_rpm
        self.prop_rpm += dt / spec.tau_prop_motor_s * (prop_cmd - self.prop_rpm)
        self.prop_thr += dt / spec.tau_inflow_s * (self.prop_rpm - self.prop_thr)
        if spec.has_skew_actuator:
            rate = math.radians(spec.skew_rate_dps) * dt
            self.skew += clip(act.skew - self.skew, -rate, rate)



def record_array(sim: Simulation) -> np.ndarray:
    """The full-rate record as an (n, len(RECORD_COLUMNS)) array."""
    if sim.record is None:
        raise ValueError("simulation was not configured with record=True")
    return np.array(sim.record, dtype=float)
