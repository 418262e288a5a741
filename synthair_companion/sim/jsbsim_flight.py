"""Fixed-wing flights from JSBSim: an independent physics source for the simulator.

The built-in simulator (``engine.py``) flies a point mass with the estimator's own
component equations; here the physics is JSBSim's (PyPI ``jsbsim``, its bundled
Cessna 172 ``c172x``: six-degree-of-freedom rigid body on a rotating WGS84 earth,
table-driven aerodynamics, piston engine and propeller). Everything downstream of
the physics is shared with the built-in simulator: the sensor models
(``sensors.py``: IMU, AHRS error, GNSS receiver, the autopilot's navigation filter,
pitot), the telemetry (``telemetry.py``: ArduPilot's message set and rates), the
fault injector (``faults_adapter.py``) and the truth CSV (``config.TRUTH_COLUMNS``).

Units: SI inside. JSBSim's feet, pounds, slugs, psf and Rankine are converted once,
where a property is read (``FT_M``, ``SLUGFT3_KGM3``, ``PSF_PA``, ``RANKINE_K``).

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

Start: airborne in trim. Trimming in wind is unreliable in JSBSim's initial
conditions, so the aircraft is trimmed (``simulation/do_simple_trim`` = 1, full
trim) in still air at the commanded true airspeed and heading; the initial
conditions are then re-run with the ground velocity ``v_air + w`` (body axes) and
the wind set, and the models are evaluated once without integrating, so the first
frame flies exactly the trimmed air-relative state.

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

Sensor effects (``SimConfig.effects``): ``vibration`` (engine vibration on the IMU,
0.12 / 0.06 / 0.10 m/s^2 rms at 2400 RPM), ``imu_bias`` and ``ahrs_error`` as in the
built-in simulator; the others (rotor drag, motor split, sideslip) are the built-in
model's and do not apply: JSBSim's aircraft has its own sideslip, and no
``--perturbation`` (it is its own truth). GNSS fixes at 5 Hz, 0.12 s latency.

Scenarios: ``jsbsim-loiter`` and ``jsbsim-straight`` (:data:`JSBSIM_SCENARIOS`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from synthair_companion.core.airdata import RHO0_KGPM3
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.sim import sensors as sens
from synthair_companion.sim.atmosphere import TURBULENCE_W20_MPS, Wind
from synthair_companion.sim.config import EARTH_R, G0, SimConfig
from synthair_companion.sim.control import clip, dcm, wrap_pi
from synthair_companion.sim.faults_adapter import make_injector, parse_fault, targets_active
from synthair_companion.sim.telemetry import ARDUPLANE_PUSHER_ESC, Snapshot, Telemetry, esc_rpm

# ---------------------------------------------------------------------- units
FT_M = 0.3048
SLUG_KG = 14.593902937206364
PSF_PA = 47.88025898033584
SLUGFT3_KGM3 = SLUG_KG / FT_M**3
RANKINE_K = 5.0 / 9.0

#: JSBSim steps per physics frame (SimConfig.dt_s 0.02 s -> JSBSim at 100 Hz).
JSBSIM_SUBSTEPS = 2
#: MIL-F-8785C probability-of-exceedance curve per turbulence level (JSBSim severity).
TURBULENCE_SEVERITY = {"none": 0, "light": 3, "moderate": 4, "severe": 6}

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


# ---------------------------------------------------------------------- scenarios
@dataclass(frozen=True)
class JsbsimScenario:
    """A JSBSim flight: aircraft, atmosphere, flight plan (SI, degrees where named)."""

    name: str
    description: str
    plan: str  # "loiter" | "straight"
    default_duration_s: float = 300.0
    aircraft: str = "c172x"
    wind_mps: float = 8.0
    wind_from_deg: float = 120.0
    turbulence: str = "moderate"
    #: Commanded true airspeed [m/s] and height above ground [m] (below 1000 ft).
    airspeed_mps: float = 41.0
    alt_agl_m: float = 250.0
    heading_deg: float = 300.0
    #: Loiter bank [deg] (positive: right, clockwise circles).
    bank_deg: float = 30.0
    #: Straight plan: length of the straight legs [m] between the 180 deg turns.
    leg_m: float = 4000.0
    #: Home latitude, longitude [deg] and altitude AMSL [m] (terrain at sea level).
    home: tuple[float, float, float] = (52.0, 4.37, 0.0)


JSBSIM_SCENARIOS: dict[str, JsbsimScenario] = {
    s.name: s for s in (
        JsbsimScenario("jsbsim-loiter", "JSBSim c172x: trimmed start at 250 m, 80 kt, "
                       "constant 30 deg bank circles (good excitation) in 8 m/s wind",
                       "loiter"),
        JsbsimScenario("jsbsim-straight", "JSBSim c172x: trimmed start at 250 m, 80 kt, "
                       "4 km straight legs joined by 180 deg turns (low excitation) in "
                       "8 m/s wind", "straight", turbulence="light"),
    )
}


def is_jsbsim_scenario(name: str) -> bool:
    return name in JSBSIM_SCENARIOS


def jsbsim_scenario_help() -> str:
    return "\n".join(
        f"  {s.name:<19} {s.description} (default {s.default_duration_s:g} s, wind "
        f"{s.wind_mps:g} m/s, {s.turbulence} turbulence)" for s in JSBSIM_SCENARIOS.values()
    )


# ---------------------------------------------------------------------- autopilot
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


# ---------------------------------------------------------------------- JSBSim quiet
def _quiet_logger(jsbsim):
    """A JSBSim logger that keeps the records instead of printing the model loading
    chatter (and the c172x's own CSV output directive, which is disabled)."""

    class _Quiet(jsbsim.FGLogger):
        def __init__(self):
            super().__init__()
            self.records: list[tuple[object, str]] = []
            self._cur: list | None = None

        def set_level(self, level) -> None:
            self._cur = [level, ""]

        def file_location(self, filename: str, line: int) -> None:
            pass

        def message(self, message: str) -> None:
            if self._cur is None:
                self._cur = [None, ""]
            self._cur[1] += message

        def format(self, format) -> None:
            pass

        def flush(self) -> None:
            if self._cur is not None:
                self.records.append((self._cur[0], self._cur[1]))
            self._cur = None

    return _Quiet()


# ---------------------------------------------------------------------- the flight
class JsbsimFlight:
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
        sc = self.scenario
        prev = jsbsim.get_logger()
        self.jsbsim_log = _quiet_logger(jsbsim)
        jsbsim.set_logger(self.jsbsim_log)
        try:
            jsbsim.FGJSBBase().debug_lvl = 0
            fdm = self.fdm = jsbsim.FGFDMExec(None)
            fdm.set_debug_level(0)
            if not fdm.load_model(sc.aircraft):
                raise RuntimeError(f"JSBSim could not load aircraft {sc.aircraft!r}")
            # The c172x ships a CSV output directive; nothing is written to the cwd.
            fdm.set_output_filename(0, "/dev/null")
            fdm.disable_output()
            fdm.set_dt(self.h)
            fdm["simulation/integrator/rate/translational"] = 1  # rectangular Euler
            fdm["simulation/randomseed"] = seed
            lat0, lon0, alt0 = sc.home
            fdm["ic/lat-geod-deg"] = lat0
            fdm["ic/long-gc-deg"] = lon0
            fdm["ic/terrain-elevation-ft"] = alt0 / FT_M
            fdm["ic/h-agl-ft"] = sc.alt_agl_m / FT_M
            fdm["ic/psi-true-deg"] = sc.heading_deg
            fdm["ic/vt-fps"] = sc.airspeed_mps / FT_M
            fdm.run_ic()
            fdm["propulsion/set-running"] = -1
            try:
                fdm["simulation/do_simple_trim"] = 1  # full trim, still air
            except jsbsim.TrimFailureError as exc:
                raise RuntimeError(f"JSBSim could not trim {sc.aircraft} at "
                                   f"{sc.airspeed_mps:g} m/s, {sc.alt_agl_m:g} m") from exc
            trim = Controls(fdm["fcs/aileron-cmd-norm"], fdm["fcs/elevator-cmd-norm"],
                            fdm["fcs/rudder-cmd-norm"], fdm["fcs/throttle-cmd-norm"])
            phi, theta, psi = (fdm["attitude/phi-rad"], fdm["attitude/theta-rad"],
                               fdm["attitude/psi-rad"])
            uvw = (fdm["velocities/u-fps"], fdm["velocities/v-fps"], fdm["velocities/w-fps"])
            # Re-initialise with the ground velocity v_air + w (body axes), then the wind.
            r = dcm(phi, theta, psi)
            w = self.wind.steady(sc.alt_agl_m)
            wb = tuple((r[i] * w[0] + r[3 + i] * w[1] + r[6 + i] * w[2]) / FT_M
                       for i in range(3))
            fdm["ic/u-fps"] = uvw[0] + wb[0]
            fdm["ic/v-fps"] = uvw[1] + wb[1]
            fdm["ic/w-fps"] = uvw[2] + wb[2]
            fdm["ic/phi-rad"], fdm["ic/theta-rad"], fdm["ic/psi-true-rad"] = phi, theta, psi
            fdm.run_ic()
            self._set_wind(w)
            w20 = TURBULENCE_W20_MPS[self.turbulence]
            sev = TURBULENCE_SEVERITY.get(self.turbulence, 4)
            fdm["atmosphere/turb-type"] = 3 if w20 > 0 else 0
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = w20 / FT_M
            fdm["atmosphere/turbulence/milspec/severity"] = sev
            # Evaluate every model at the initial state with the wind, without
            # integrating: the first frame's forces are those of the trimmed flight.
            fdm.suspend_integration()
            fdm.run()
            fdm.resume_integration()
        finally:
            jsbsim.set_logger(prev)
        self.ap = JsbsimAutopilot(trim, theta)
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

    def _set_wind(self, w) -> None:
        f = self.fdm
        f["atmosphere/wind-north-fps"] = w[0] / FT_M
        f["atmosphere/wind-east-fps"] = w[1] / FT_M
        f["atmosphere/wind-down-fps"] = w[2] / FT_M
        self.w_mean = w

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

    # ------------------------------------------------------------------ outputs
    def _truth_row(self, t, r, wind, tas, k_e2t) -> tuple:
        v = self.v
        an, ae, ad = v[0] - wind[0], v[1] - wind[1], v[2] - wind[2]
        u = r[0] * an + r[3] * ae + r[6] * ad
        vb = r[1] * an + r[4] * ae + r[7] * ad
        w = r[2] * an + r[5] * ae + r[8] * ad
        alpha = math.degrees(math.atan2(w, u)) if u * u + w * w > 1e-6 else 0.0
        beta = math.degrees(math.asin(clip(vb / tas, -1.0, 1.0))) if tas > 1e-6 else 0.0
        act = targets_active(self.faults, t)
        return (self.cfg.t0_epoch + t, tas, tas / k_e2t, wind[0], wind[1], wind[2], alpha,
                beta, 90.0, "forward", 1, int(act["pitot"]), int(act["gnss"]),
                int(act["rpm"]))

    def _sensors_and_telemetry(self, t, r, att, acc, k_e2t) -> list[bytes]:
        s = self.snap
        inj = self.injector
        s.t = t
        a_meas, g_meas = self.imu.sample(acc, self.rates, 0.0, self.rpm)
        s.acc, s.gyr = a_meas, g_meas
        e = self.ahrs_err.step()
        s.att = (att[0] + e[0], att[1] + e[1], wrap_pi(att[2] + e[2]))
        # Navigation filter (GLOBAL_POSITION_INT): IMU propagation + delayed fixes.
        pos = (int(round(self.lat * 1e7)), int(round(self.lon * 1e7)), self.alt)
        lost = any(f.kind == "gnss-loss" and f.active(t) for f in self.faults)
        sens.navigation(s, r, a_meas, t, self.v, pos, self.gnss, self.nav, inj, lost, G0)
        s.lat_e7, s.lon_e7 = pos[0], pos[1]
        s.alt_amsl_m = self.alt
        s.rel_alt_m = self.h_agl
        s.static_pa = self.static_pa
        s.temp_c = self.temp_k - 273.15
        if self.k % self.pitot_period == 0:
            self._pitot(t, k_e2t)
        s.armed = True
        s.mode = self.plan.mode_name
        s.vtol_state = 0
        s.landed_state = mavlink.MAV_LANDED_STATE_IN_AIR
        thr = self._g_thr_pos()
        s.throttle_pct = int(round(100.0 * thr))
        s.battery_v = 28.0 - 0.0002 * self.mah
        s.current_a = 12.0
        self.mah += s.current_a * self.dt / 3.6
        out = []
        for name in self.telemetry.due(t):
            if name == "ESC_TELEMETRY_1_TO_4":
                self._esc(t)
            elif name == "SERVO_OUTPUT_RAW":
                c = self._ctl
                # ArduPlane outputs: 1 aileron, 2 elevator, 3 throttle, 4 rudder.
                s.servo = (1500 + 400 * c.aileron, 1500 + 400 * c.elevator,
                           1000 + 1000 * c.throttle, 1500 + 400 * c.rudder, 0, 0, 0, 0, 0)
            fr = self.telemetry.pack(name, s)
            if fr is not None:
                out.append(fr)
        return out

    def _pitot(self, t: float, k_e2t: float) -> None:
        """Pitot sample (20 Hz): EAS of the instantaneous body air velocity with JSBSim's
        density, ``dp = EAS^2 / ratio`` (ArduPilot's convention) + 1 Pa noise, faults."""
        s = self.snap
        u, v, w = self.uvw
        eas = sens.pitot_eas(u, v, w, k_e2t)
        ratio = sens.ARSPD_RATIO
        dp = eas * eas / ratio + 1.0 * self._pitot_n.next()[0]
        eas_meas = math.sqrt(ratio * dp) if dp > 0 else 0.0
        eas_f = self.injector.airspeed(t, eas_meas, "pitot")
        if eas_f != eas_meas or any(f.target == "pitot" and f.active(t) for f in self.faults):
            dp = eas_f * eas_f / ratio
        s.dp_pa = dp
        s.eas_mps = eas_f

    def _esc(self, t: float) -> None:
        """The engine's RPM as ESC 3 (ArduPlane's throttle output SERVO3), as the
        built-in fixed wing reports its motor."""
        n = self._esc_n.next()
        rpm = max(0.0, self.rpm + 15.0 * n[0]) if self.rpm > 100 else 0.0
        rpm = self.injector.rpm(t, rpm, "pusher")
        self.snap.esc_rpm = esc_rpm(ARDUPLANE_PUSHER_ESC, (), rpm)


def record_array(flight: JsbsimFlight) -> np.ndarray:
    """The per-frame record as an (n, len(RECORD_COLUMNS)) array."""
    if flight.record is None:
        raise ValueError("flight was not configured with record=True")
    return np.array(flight.record, dtype=float)
