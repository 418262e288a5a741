"""Fixed-wing flights from JSBSim: an independent physics source for the simulator.

The built-in simulator (``engine.py``) flies a point mass with the estimator's own
component equations; here the physics is JSBSim's (PyPI ``jsbsim``, its bundled
Cessna 172 ``c172x``: six-degree-of-freedom rigid body on a rotating WGS84 earth,
table-driven aerodynamics, piston engine and propeller). Everything downstream of
the physics is shared with the built-in simulator: the sensor models
(``sensors.py``: IMU, AHRS error, GNSS receiver, the autopilot's navigation filter,
pitot), the telemetry (``telemetry.py``: ArduPilot's message set and rates), the
fault injector (``faults_adapter.py``) and the truth CSV (``config.TRUTH_COLUMNS``).

This module is the flight loop; ``jsbsim_setup`` loads and trims the aircraft (units,
start in wind), ``jsbsim_control`` flies it (autopilot and flight plans),
``jsbsim_outputs`` turns each frame into truth, sensor readings and telemetry.

Property mapping and sign conventions (JSBSim 1.3):

* wind: ``atmosphere/wind-{north,east,down}-fps`` is the velocity of the air mass
  (NED, "blowing towards"); a wind *from* ``psi_from`` is
  ``w = -W (cos psi_from, sin psi_from, 0)``, as ``atmosphere.Wind.steady``. The
  steady wind follows the built-in boundary layer, ``W(h) = W_50 (h / 50 m)^(1/7)``,
  re-set every frame at the current height.
* turbulence: ``atmosphere/turb-type`` 3 (MIL-F-8785C Dryden, "Milspec" form),
  ``atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps`` = W20 of our level
  (``atmosphere.TURBULENCE_W20_MPS``: light 7, moderate 14, severe 21 m/s) and
  ``.../severity`` = its probability-of-exceedance curve (light 3 = 1e-2,
  moderate 4 = 1e-3, severe 6 = 1e-5; it only matters above 1000 ft). JSBSim
  evaluates the low-altitude scales at the altitude above *sea level*, so the
  terrain is at sea level (home 0 m AMSL) and the flights stay below 1000 ft: there
  sigma_w = 0.1 W20 and sigma_u = sigma_w / (0.177 + 0.000823 h[ft])^0.4, the
  built-in model's scales. Its random generator is seeded once through
  ``simulation/randomseed``.
* truth: ``v_g = velocities/v-{north,east,down}-fps`` (ground velocity, NED),
  ``w = atmosphere/total-wind-{north,east,down}-fps`` (steady + turbulence) and
  JSBSim's own ``velocities/vtrue-fps = |R_Eb^T (v_g - w)|``. JSBSim runs
  Propagate first in a frame, then the atmosphere, winds, forces and auxiliary
  values at the new state, so after ``run()`` all of them belong to one instant and
  ``tas_true_mps = |v_g - w|`` (computed from the numbers written) agrees with
  ``vtrue-fps`` to 1e-8 m/s (tested to 1e-6).
* specific force: ``f = forces/fb{x,y,z}-total-lbs / inertia/mass-slugs`` (body FRD:
  aerodynamics + propeller + gear, no gravity; lbf / slug = ft/s^2) at the same
  instant.
  ``accelerations/N{x,y,z}`` are the same quantity one frame late (Auxiliary runs
  before the force models) and are not used.
* attitude ``attitude/{phi,theta,psi}-rad`` (relative to the local NED frame), body
  rates ``velocities/{p,q,r}i-rad_sec`` (inertial: what a gyro measures, Earth rate
  included), body air velocity ``velocities/{u,v,w}-aero-fps``, position
  ``position/lat-geod-deg``, ``position/long-gc-deg``, ``position/h-sl-meters``, air
  ``atmosphere/{rho-slugs_ft3,P-psf,T-R}``, engine ``propulsion/engine/engine-rpm``.
* controls: ``fcs/aileron-cmd-norm`` (+ rolls right), ``fcs/elevator-cmd-norm``
  (+ pitches nose *down*), ``fcs/rudder-cmd-norm`` (+ yaws nose *left*),
  ``fcs/throttle-cmd-norm`` (0..1); the trim's ``fcs/pitch-trim-cmd-norm`` is kept.

Time base: the physics frame is ``SimConfig.dt_s`` (0.02 s: telemetry and truth at
50 Hz), split into ``JSBSIM_SUBSTEPS`` JSBSim steps (100 Hz). JSBSim's translational
rate integrator is set to rectangular Euler (``simulation/integrator/rate/
translational`` = 1), ``v_{j+1} = v_j + h a_j``: its default Adams-Bashforth 2
blends the last two accelerations, so a frame's velocity change would not be the
specific force of any instant (0.2 m/s^2 rms per 20 ms in moderate turbulence, an
integrator artefact). The IMU is a delta-velocity IMU: at frame ``k``

    f_imu,k = R_Eb,k^T mean_j (R_Eb,j f_j)      (the substeps j of frame k-1 -> k)

so ``R_Eb,k f_imu,k + g = (v_k - v_{k-1}) / dt`` up to the rotating-earth terms
JSBSim integrates (Coriolis, the WGS84 gravity vs g = 9.80665 m/s^2): below
0.01 m/s^2 measured, 0.03 m/s^2 tested.

Sensor effects (``SimConfig.effects``): ``vibration`` (engine vibration on the IMU,
0.12 / 0.06 / 0.10 m/s^2 rms at 2400 RPM), ``imu_bias`` and ``ahrs_error`` as in the
built-in simulator; the others (rotor drag, motor split, sideslip) are the built-in
model's and do not apply: JSBSim's aircraft has its own sideslip, and no
``--perturbation`` (it is its own truth). GNSS fixes at 5 Hz, 0.12 s latency.

Scenarios: ``jsbsim-loiter`` and ``jsbsim-straight`` (``jsbsim_scenarios``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np

from synthair_companion.core.airdata import RHO0_KGPM3
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.sim import sensors as sens
from synthair_companion.sim.atmosphere import TURBULENCE_W20_MPS, Wind
from synthair_companion.sim.config import EARTH_R, G0, SimConfig
from synthair_companion.sim.control import clip, dcm
from synthair_companion.sim.faults_adapter import make_injector, parse_fault
from synthair_companion.sim.jsbsim_control import (
    Controls,
    JsbsimAutopilot,
    LoiterPlan,
    StraightPlan,
)
from synthair_companion.sim.jsbsim_outputs import JsbsimOutputs
from synthair_companion.sim.jsbsim_scenarios import JSBSIM_SCENARIOS
from synthair_companion.sim.jsbsim_setup import (
    FT_M,
    PSF_PA,
    RANKINE_K,
    SLUGFT3_KGM3,
    start_trimmed,
)
from synthair_companion.sim.telemetry import Snapshot, Telemetry

#: JSBSim steps per physics frame (SimConfig.dt_s 0.02 s -> JSBSim at 100 Hz).
JSBSIM_SUBSTEPS = 2

#: Columns of :attr:`JsbsimFlight.record` (one row per frame, ``record=True``), SI.
#: ``ax..az``: the IMU's true specific force (body FRD); ``an..ad``: the frame's mean
#: kinematic acceleration R f + g0 (NED); ``wm*``: steady wind, ``wt*``: total wind;
#: ``tas_true = |v - wt|``, ``tas_jsbsim`` = velocities/vtrue-fps, ``tas_mean = |v - wm|``.
RECORD_COLUMNS = (
    "t", "lat", "lon", "alt", "pn", "pe", "pd", "vn", "ve", "vd", "roll", "pitch", "yaw",
    "p", "q", "r", "ax", "ay", "az", "an", "ae", "ad", "wmn", "wme", "wmd", "wtn", "wte",
    "wtd", "tas_true", "tas_jsbsim", "tas_mean", "u", "v", "w", "eas", "rho", "rpm",
    "bank_cmd", "h_cmd", "va_cmd", "aileron", "elevator", "rudder", "throttle",
)


class JsbsimFlight(JsbsimOutputs):
    """One JSBSim flight with the interface of :class:`engine.Simulation` that the
    writer and the live streamer use: :meth:`steps` yields (epoch time, frames),
    ``t``, ``dt``, ``duration_s``, ``cfg``, ``telemetry``, ``snap``, ``faults``,
    ``truth_sink`` (a callable taking a TRUTH_COLUMNS tuple) and, with
    ``cfg.record``, :attr:`record` (RECORD_COLUMNS rows)."""

    def __init__(self, cfg: SimConfig, truth_sink: Callable[[tuple], None] | None = None):
        try:
            import jsbsim
        except ImportError as exc:  # pragma: no cover - a runtime dependency
            raise RuntimeError("the jsbsim-* scenarios need the 'jsbsim' package "
                               "(pip install 'jsbsim>=1.3,<1.4')") from exc
        if cfg.scenario not in JSBSIM_SCENARIOS:
            raise ValueError(f"unknown JSBSim scenario {cfg.scenario!r} (choose from "
                             f"{', '.join(JSBSIM_SCENARIOS)})")
        if cfg.truth_wind not in ("total", "mean"):
            raise ValueError(f"truth_wind {cfg.truth_wind!r}: 'total' or 'mean'")
        self.cfg = cfg
        sc = self.scenario = JSBSIM_SCENARIOS[cfg.scenario]
        self.duration_s = float(cfg.duration_s) if cfg.duration_s is not None \
            else sc.default_duration_s
        self.dt = dt = cfg.dt_s
        self.h = dt / JSBSIM_SUBSTEPS
        self.wind_mps = sc.wind_mps if cfg.wind_mps is None else float(cfg.wind_mps)
        self.wind_from_deg = sc.wind_from_deg if cfg.wind_from_deg is None \
            else float(cfg.wind_from_deg)
        self.turbulence = sc.turbulence if cfg.turbulence is None else cfg.turbulence
        if self.turbulence not in TURBULENCE_W20_MPS:
            raise ValueError(f"turbulence {self.turbulence!r}: choose from "
                             f"{', '.join(TURBULENCE_W20_MPS)}")
        self.faults = [parse_fault(f) if isinstance(f, str) else f for f in cfg.faults]
        self.injector = make_injector(self.faults, cfg.seed)
        ss = np.random.SeedSequence(int(cfg.seed))
        (r_jsb, r_wind, r_imu, r_ahrs, r_gnss, r_pitot, r_esc) = (
            np.random.default_rng(s) for s in ss.spawn(7))
        # Steady wind (with shear) of the built-in atmosphere; JSBSim makes the gusts.
        self.wind = Wind(self.wind_mps, self.wind_from_deg, "none", r_wind, dt)
        vib = cfg.has("vibration")
        bias = cfg.has("imu_bias")
        # Engine vibration left after the autopilot's IMU filter, at the c172x's
        # cruise 2400 RPM; sensors.Imu scales it with (RPM / 8000)^2.
        k_vib = (8000.0 / 2400.0) ** 2
        self.imu = sens.Imu(r_imu, 1.0 / dt, (0.0, 0.0, 0.0),
                            tuple(k_vib * x for x in (0.12, 0.06, 0.10)) if vib else
                            (0.0, 0.0, 0.0), 0.02 if bias else 0.0, 0.002 if bias else 0.0)
        d2r = math.pi / 180.0
        self.ahrs_err = sens.FirstOrder3(r_ahrs, dt, 20.0, (0.3 * d2r, 0.3 * d2r, 1.0 * d2r)
                                         if cfg.has("ahrs_error") else (0.0, 0.0, 0.0))
        self.gnss = sens.Gnss(r_gnss, 5.0)
        self.nav = sens.NavFilter(dt, self.gnss.latency)
        self._pitot_n = sens.NoiseBlock(r_pitot, 1)
        self._esc_n = sens.NoiseBlock(r_esc, 1)
        self.telemetry = Telemetry(mavlink.MAV_TYPE_FIXED_WING, False, False, dt)
        self.truth_sink = truth_sink
        self._truth_total = cfg.truth_wind == "total"
        self.truth_every = max(1, int(round(1.0 / (cfg.truth_rate_hz * dt))))
        self.pitot_period = max(1, int(round(0.05 / dt)))  # 20 Hz pitot sampling
        self.record: list[tuple] | None = [] if cfg.record else None
        self.plan = LoiterPlan(sc) if sc.plan == "loiter" else StraightPlan(sc)
        self.lat0, self.lon0, self.alt0 = sc.home
        self.t = 0.0
        self.k = 0
        self.mah = 0.0
        self.snap = Snapshot()
        self.snap.extra["epoch"] = cfg.t0_epoch
        self._esc_rpm = 0.0
        self.jsbsim_version = jsbsim.__version__
        self._start(jsbsim, int(r_jsb.integers(1, 2**31 - 1)))
    # ------------------------------------------------------------------ JSBSim setup
    def _start(self, jsbsim, seed: int) -> None:
        st = start_trimmed(jsbsim, self.scenario, self.h, seed, self.wind, self.turbulence)
        self.fdm, self.jsbsim_log, self.w_mean = st.fdm, st.log, st.wind
        self.ap = JsbsimAutopilot(st.trim, st.theta_trim)
        self._bind()
        self._read_forces()
        self._f_ned_mean = self._f_ned()
        self._read_state()
        self.nav.reset(self.v)

    def _bind(self) -> None:
        pm = self.fdm.get_property_manager()

        def get(path: str):
            node = pm.get_node(path)
            if node is None:
                raise RuntimeError(f"JSBSim property {path!r} does not exist")
            return node.get_double_value

        def put(path: str):
            return pm.get_node(path).set_double_value

        self._g_force = tuple(get(f"forces/fb{a}-total-lbs") for a in "xyz")
        self._g_mass = get("inertia/mass-slugs")
        self._g_att = tuple(get(f"attitude/{a}-rad") for a in ("phi", "theta", "psi"))
        self._g_vel = tuple(get(f"velocities/v-{a}-fps") for a in ("north", "east", "down"))
        self._g_wind = tuple(get(f"atmosphere/total-wind-{a}-fps")
                             for a in ("north", "east", "down"))
        self._g_rates = tuple(get(f"velocities/{a}i-rad_sec") for a in "pqr")
        self._g_uvw = tuple(get(f"velocities/{a}-aero-fps") for a in "uvw")
        self._g_vtrue = get("velocities/vtrue-fps")
        self._g_pos = (get("position/lat-geod-deg"), get("position/long-gc-deg"),
                       get("position/h-sl-meters"))
        self._g_air = (get("atmosphere/rho-slugs_ft3"), get("atmosphere/P-psf"),
                       get("atmosphere/T-R"))
        self._g_rpm = get("propulsion/engine/engine-rpm")
        self._g_thr_pos = get("fcs/throttle-pos-norm")
        self._p_ctl = (put("fcs/aileron-cmd-norm"), put("fcs/elevator-cmd-norm"),
                       put("fcs/rudder-cmd-norm"), put("fcs/throttle-cmd-norm"))
        self._p_wind = tuple(put(f"atmosphere/wind-{a}-fps") for a in ("north", "east", "down"))
        self._ctl = Controls(*(self.fdm[f"fcs/{n}-cmd-norm"]
                               for n in ("aileron", "elevator", "rudder", "throttle")))
    # ------------------------------------------------------------------ state
    def _read_forces(self) -> None:
        m = self._g_mass()
        gf = self._g_force
        k = FT_M / m  # lbf / slug = ft/s^2
        self._f = (gf[0]() * k, gf[1]() * k, gf[2]() * k)
        ga = self._g_att
        self._att = (ga[0](), ga[1](), ga[2]())

    def _f_ned(self) -> tuple[float, float, float]:
        r = dcm(*self._att)
        f = self._f
        return (r[0] * f[0] + r[1] * f[1] + r[2] * f[2],
                r[3] * f[0] + r[4] * f[1] + r[5] * f[2],
                r[6] * f[0] + r[7] * f[1] + r[8] * f[2])

    def _read_state(self) -> None:
        """Everything of the current JSBSim instant, in SI."""
        gv, gw, gr, gu = self._g_vel, self._g_wind, self._g_rates, self._g_uvw
        self.v = (gv[0]() * FT_M, gv[1]() * FT_M, gv[2]() * FT_M)
        self.w_total = (gw[0]() * FT_M, gw[1]() * FT_M, gw[2]() * FT_M)
        self.rates = (gr[0](), gr[1](), gr[2]())
        self.uvw = (gu[0]() * FT_M, gu[1]() * FT_M, gu[2]() * FT_M)
        self.vtrue = self._g_vtrue() * FT_M
        gp = self._g_pos
        self.lat, self.lon, self.alt = gp[0](), gp[1](), gp[2]()
        rho, p, temp = self._g_air
        self.rho = rho() * SLUGFT3_KGM3
        self.static_pa = p() * PSF_PA
        self.temp_k = temp() * RANKINE_K
        self.rpm = self._g_rpm()
        # Local flat-earth position from home (guidance and the record only).
        self.pn = math.radians(self.lat - self.lat0) * EARTH_R
        self.pe = math.radians(self.lon - self.lon0) * EARTH_R * math.cos(
            math.radians(self.lat0))
        self.h_agl = self.alt - self.alt0

    # ------------------------------------------------------------------ main loop
    def steps(self) -> Iterator[tuple[float, list[bytes]]]:
        """(epoch time, frames sent at that time) for every frame until the duration."""
        n = int(round(self.duration_s / self.dt))
        t0 = self.cfg.t0_epoch
        while self.k <= n:
            frames = self.step()
            if frames:
                yield t0 + self.t - self.dt, frames

    def step(self) -> list[bytes]:
        """Outputs at the current instant, then the autopilot and one frame of JSBSim."""
        t, dt = self.t, self.dt
        att = self._att
        r = dcm(*att)
        fm = self._f_ned_mean
        # The IMU's specific force: the frame's mean NED specific force in today's axes.
        acc = (r[0] * fm[0] + r[3] * fm[1] + r[6] * fm[2],
               r[1] * fm[0] + r[4] * fm[1] + r[7] * fm[2],
               r[2] * fm[0] + r[5] * fm[1] + r[8] * fm[2])
        v, wt, wm = self.v, self.w_total, self.w_mean
        tas = math.sqrt((v[0] - wt[0]) ** 2 + (v[1] - wt[1]) ** 2 + (v[2] - wt[2]) ** 2)
        tas_mean = math.sqrt((v[0] - wm[0]) ** 2 + (v[1] - wm[1]) ** 2 + (v[2] - wm[2]) ** 2)
        k_e2t = math.sqrt(RHO0_KGPM3 / self.rho)  # EAS2TAS of JSBSim's density
        u, vb, w = self.uvw
        beta = math.asin(clip(vb / tas, -1.0, 1.0)) if tas > 1e-6 else 0.0

        # ---- guidance and control for this frame
        cmd = self.plan.command(t, self.pn, self.pe, v[0], v[1])
        ctl = self.ap.update(cmd, att[0], att[1], self.rates[0], self.rates[1], beta,
                             self.h_agl, -v[2], self.vtrue, dt)
        self._ctl = ctl

        # ---- truth, record, sensors and telemetry at t
        if self.k % self.truth_every == 0 and self.truth_sink is not None:
            if self._truth_total:
                self.truth_sink(self._truth_row(t, r, wt, tas, k_e2t))
            else:
                self.truth_sink(self._truth_row(t, r, wm, tas_mean, k_e2t))
        if self.record is not None:
            self.record.append((
                t, self.lat, self.lon, self.alt, self.pn, self.pe, -self.h_agl, *v, *att,
                *self.rates, *acc, fm[0], fm[1], fm[2] + G0, *wm, *wt, tas, self.vtrue,
                tas_mean, u, vb, w, tas / k_e2t, self.rho, self.rpm, cmd.bank_rad,
                cmd.alt_agl_m, cmd.airspeed_mps, ctl.aileron, ctl.elevator, ctl.rudder,
                ctl.throttle,
            ))
        frames = self._sensors_and_telemetry(t, r, att, acc, k_e2t)

        # ---- one frame of JSBSim
        pc = self._p_ctl
        pc[0](ctl.aileron)
        pc[1](ctl.elevator)
        pc[2](ctl.rudder)
        pc[3](ctl.throttle)
        if self.wind_mps > 0.0:
            wm = self.wind.steady(self.h_agl)
            pw = self._p_wind
            pw[0](wm[0] / FT_M)
            pw[1](wm[1] / FT_M)
            pw[2](wm[2] / FT_M)
            self.w_mean = wm
        sn = se = sd = 0.0
        run = self.fdm.run
        for _ in range(JSBSIM_SUBSTEPS):
            f = self._f_ned()  # the specific force that drives this substep
            sn += f[0]
            se += f[1]
            sd += f[2]
            if not run():
                raise RuntimeError(f"JSBSim stopped at t = {t:.2f} s")
            self._read_forces()
        n = float(JSBSIM_SUBSTEPS)
        self._f_ned_mean = (sn / n, se / n, sd / n)
        self._read_state()
        self.k += 1
        self.t = self.k * dt
        return frames


def record_array(flight: JsbsimFlight) -> np.ndarray:
    """The per-frame record as an (n, len(RECORD_COLUMNS)) array."""
    if flight.record is None:
        raise ValueError("flight was not configured with record=True")
    return np.array(flight.record, dtype=float)
