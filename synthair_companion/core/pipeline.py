"""The one pipeline: samples in, estimates out (synchronise -> prefilter -> EKF).

Used unchanged by ``synthair process``, the daemon and the simulator tests. It never
reads the clock: time comes from the samples only. Monitors (fault detection) hook
in through ``StepResult`` (innovations) and ``exclude`` (measurements to leave out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from synthair_companion.core import samples as S
from synthair_companion.core.butterworth import AdaptiveButter2
from synthair_companion.core.ekf import AirDataEkf, Noise
from synthair_companion.core.frames import dcm_body_to_ned, wrap_pi
from synthair_companion.core.synchroniser import StepInputs, Synchroniser
from synthair_companion.core.takeoff import TakeoffDetector
from synthair_companion.models import ModelInputs, build_force_model
from synthair_companion.settings.profile import Profile

#: Zero-sideslip pseudo-measurement variance used by the kinematic estimator when the
#: profile sets none [(m/s)^2]: 1 m/s at 20 m/s is about 3 deg of sideslip.
DEFAULT_R_SIDESLIP = 1.0
#: Prefilter cutoff is capped at this fraction of the step rate (a 5 Hz cutoff cannot
#: run on a 10 Hz stream; 0.4 fs keeps the bilinear transform well-behaved).
MAX_CUTOFF_FRACTION = 0.4
#: Variance inflation of an excluded (faulty) measurement, reported in the innovation
#: covariance so monitors see how uncertain the estimate became.
EXCLUDED_R_GAIN = 1e4

#: The vertical wind's initial variance relative to the horizontal one: vertical wind
#: is close to zero (the paper gives it a Q ten times smaller), so (0.5 m/s)^2 for 25.
VERTICAL_WIND_P0_FRACTION = 0.01
#: Time constant of the running accelerometer-noise estimate [s].
ACCEL_NOISE_TAU_S = 2.0

MEAS_NAMES = ("gnss_n", "gnss_e", "gnss_d", "accel_x", "accel_y", "accel_z", "sideslip")


#: Plausibility limits at the pipeline's entry (every sample source, not only MAVLink):
#: 16 g, 35 rad/s, 150 m/s, 300 m/s of airspeed, 30 000 RPM.
_LIMITS = {"accel": 16 * 9.80665, "gyro": 35.0, "vel": 150.0, "tas": 300.0, "rpm": 30_000.0}


def _ok(values, limit: float) -> bool:
    return all(math.isfinite(v) and abs(v) <= limit for v in values)


def _plausible(s) -> bool:
    """Reject non-finite or physically impossible samples before they reach the state."""
    if isinstance(s, S.ImuSample):
        return _ok(s.accel_frd_mps2, _LIMITS["accel"]) and _ok(s.gyro_frd_radps, _LIMITS["gyro"])
    if isinstance(s, S.AttitudeSample):
        return _ok((s.roll_rad, s.pitch_rad, s.yaw_rad), 10.0)
    if isinstance(s, S.VelocitySample):
        vn, ve, vd = s.vel_ned_mps
        return _ok((vn, ve), _LIMITS["vel"]) and (math.isnan(vd) or _ok((vd,), _LIMITS["vel"]))
    if isinstance(s, S.PitotSample):
        return _ok((s.tas_mps, s.eas_mps), _LIMITS["tas"])
    if isinstance(s, S.RpmSample):
        return _ok((s.rpm,), _LIMITS["rpm"])
    if isinstance(s, S.SkewSample):
        return _ok((s.skew_rad,), 10.0)
    return math.isfinite(s.t_s)


def az_skew_gain(skew_rad: float) -> float:
    """Paper Eq. 38: a_z covariance gain 10^2 up to 60 deg skew, log-linear to 1 at 70."""
    lam = math.degrees(skew_rad)
    if lam <= 60.0:
        return 100.0
    if lam < 70.0:
        return 10.0 ** (-2.0 * (lam - 70.0) / (70.0 - 60.0))
    return 1.0


@dataclass(slots=True)
class StepResult:
    """One filter step's estimate and diagnostics (SI units, NED / body FRD)."""

    t_s: float
    rx_s: float
    dt_s: float
    airspeed_mps: float
    airspeed_sigma_mps: float
    pitot_tas_mps: float | None
    wind_ned_mps: tuple[float, float, float]
    wind_var: tuple[float, float, float]
    vel_body_mps: tuple[float, float, float]
    alpha_deg: float
    beta_deg: float
    converging: bool
    valid: bool
    #: measurement name -> (innovation, innovation variance); includes excluded ones
    innovations: dict[str, tuple[float, float]] = field(default_factory=dict)
    used: tuple[str, ...] = ()
    inputs: StepInputs | None = None
    faults: dict[str, int] = field(default_factory=dict)
    #: this step's GNSS fix failed the outlier gate (reported, not fused)
    gnss_gated: bool = False
    #: total heading change since the filter started [deg] (excitation, see Pipeline)
    heading_change_deg: float = 0.0
    #: the estimate is observable: a force model, or enough heading change (kinematic)
    excited: bool = True


@dataclass
class PipelineCounters:
    nonfinite_reset: int = 0
    gnss_gated: int = 0
    rejected_samples: int = 0
    steps_without_attitude: int = 0
    reinitialisations: int = 0
    model_inputs_missing: dict[str, int] = field(default_factory=dict)


class Pipeline:
    """Feed samples with :meth:`feed`; each completed filter step returns a StepResult."""

    def __init__(self, profile: Profile, estimator: str | None = None):
        self.profile = profile
        self.estimator = profile.estimator_name(estimator)
        f = profile.filter
        self.sync = Synchroniser(f.rate_hz, f.staleness_s, f.max_gap_s)
        self.takeoff = TakeoffDetector(profile.takeoff)
        n = profile.noise
        self.noise = Noise(
            q_accel=np.array(n.q_accel), q_gyro=np.array(n.q_gyro), q_wind=np.array(n.q_wind),
            r_gnss=np.array(n.r_gnss), r_accel_model=np.array(n.r_accel_model),
            r_sideslip=n.r_sideslip, reference_rate_hz=n.reference_rate_hz,
        )
        self.ekf = AirDataEkf(self.noise)
        self.model = (
            build_force_model(profile.model, profile.vehicle.mass_kg)
            if self.estimator == "force-model"
            else None
        )
        r_ss = n.r_sideslip
        if self.estimator == "kinematic" and r_ss is None:
            r_ss = DEFAULT_R_SIDESLIP
        if self.model is not None and self.model.axes[1]:
            r_ss = None  # the lateral model replaces the pseudo-measurement
        self.r_sideslip = r_ss
        self.fixed_skew = profile.fixed_skew_rad()
        self.has_skew_input = profile.has_skew_input
        self.counters = PipelineCounters()
        #: Measurement names a monitor has excluded (see MEAS_NAMES; "gnss" = all 3).
        self.exclude: set[str] = set()
        self._started_t: float | None = None
        self._last_step_t: float | None = None
        self._prefilter = AdaptiveButter2(9, f.prefilter_hz, MAX_CUTOFF_FRACTION)
        self._accel_hf_var = np.zeros(3)
        self._heading_change = 0.0
        self._last_yaw: float | None = None
        self._last_result: StepResult | None = None

    # ------------------------------------------------------------------ entry point
    def feed(self, s: S.Sample) -> StepResult | None:
        if not _plausible(s):
            self.counters.rejected_samples += 1
            return None
        sync = self.sync
        if isinstance(s, S.ImuSample):
            inputs = sync.imu_sample(s)
            if inputs is None:
                return None
            return self._step(inputs)
        if isinstance(s, S.AttitudeSample):
            sync.attitude_sample(s)
        elif isinstance(s, S.VelocitySample):
            sync.velocity_sample(s)
            self.takeoff.velocity(s)
        elif isinstance(s, S.PitotSample):
            sync.pitot_sample(s)
        elif isinstance(s, S.RpmSample):
            sync.rpm_sample(s)
        elif isinstance(s, S.SkewSample):
            sync.skew_sample(s)
        elif isinstance(s, S.LandedSample):
            self.takeoff.landed(s)
        elif isinstance(s, S.AltitudeSample):
            self.takeoff.altitude(s)
        return None

    @property
    def running(self) -> bool:
        return self._started_t is not None

    @property
    def last_result(self) -> StepResult | None:
        return self._last_result

    # ------------------------------------------------------------------ one step
    def _start(self, inp: StepInputs, r_eb: np.ndarray) -> None:
        f = self.profile.filter
        vel = self.sync.last_velocity
        v0 = np.zeros(3)
        if f.init_from_gnss and vel is not None and inp.t_s - vel.t_s <= f.staleness_s:
            vn = np.array(vel.vel_ned_mps)
            if not np.isfinite(vn[2]):
                vn[2] = 0.0
            v0 = r_eb.T @ vn  # zero wind: air velocity = ground velocity
        if f.p0_wind is not None:
            wind_var = np.array((f.p0_wind, f.p0_wind, f.p0_wind * VERTICAL_WIND_P0_FRACTION))
        else:  # paper V.C: the wind's process noise value
            gain = f.quick_convergence_gain if f.quick_convergence_s else 1.0
            wind_var = np.maximum(self.noise.q_wind * gain, 1e-6)
        self.ekf.initialise(v0, f.p0_velocity, wind_var)
        if self._started_t is not None:
            self.counters.reinitialisations += 1
        self._started_t = inp.t_s
        self._heading_change = 0.0
        self._last_yaw = None
        self._prefilter.reset()

    def _step(self, inp: StepInputs) -> StepResult | None:
        if not self.takeoff.in_air:
            self._started_t = None
            return None
        if inp.attitude is None:
            self.counters.steps_without_attitude += 1
            return None
        f = self.profile.filter
        roll, pitch, yaw = inp.attitude
        r_eb = dcm_body_to_ned(roll, pitch, yaw)
        if (
            self._started_t is None
            or (self._last_step_t is not None and inp.t_s - self._last_step_t > f.reinit_gap_s)
        ):
            self._start(inp, r_eb)
        self._last_step_t = inp.t_s
        # Excitation (Borup et al. Section V: the kinematic wind estimate converges only
        # under persistence of excitation). Its practical measure here: how much the
        # heading has turned since the filter started.
        if self._last_yaw is not None:
            self._heading_change += abs(wrap_pi(yaw - self._last_yaw))
        self._last_yaw = yaw

        # Prefilter (paper Section V): accel, gyro and the model inputs alike.
        rpm_p = inp.pusher_rpm if inp.pusher_rpm is not None else 0.0
        rpm_h = inp.hover_rpm if inp.hover_rpm is not None else 0.0
        skew = inp.skew_rad if inp.skew_rad is not None else self.fixed_skew
        raw = np.array((*inp.accel, *inp.gyro, rpm_p, rpm_h, skew))
        filt = self._prefilter(raw, inp.dt_s)
        accel = filt[:3]
        gyro = (float(filt[3]), float(filt[4]), float(filt[5]))

        ekf = self.ekf
        converging = inp.t_s - self._started_t < f.quick_convergence_s
        if f.adaptive_accel_noise:
            # Vibration-aware process noise: the high-frequency part the prefilter
            # removes shows how noisy the accelerometer is right now (rotors in hover,
            # turbulence). Its variance [(m/s^2)^2] times the reference step
            # 1/reference_rate_hz is a velocity variance per reference step, the unit of
            # q_accel; it floors the configured value.
            hf = raw[:3] - accel
            a = min(inp.dt_s / ACCEL_NOISE_TAU_S, 1.0)
            self._accel_hf_var += a * (hf * hf - self._accel_hf_var)
            ekf.accel_var_floor = self._accel_hf_var / self.noise.reference_rate_hz
        ekf.predict(inp.dt_s, accel, gyro, r_eb, f.quick_convergence_gain if converging else 1.0)

        rows: list[np.ndarray] = []
        innov: list[float] = []
        rdiag: list[float] = []
        names: list[str] = []
        diag: dict[str, tuple[float, float]] = {}
        excluded_rows: list[tuple[str, np.ndarray, float, float]] = []

        def add(name: str, h_row: np.ndarray, y: float, r: float) -> None:
            if name in self.exclude or (name.startswith("gnss") and "gnss" in self.exclude):
                excluded_rows.append((name, h_row, y, r * EXCLUDED_R_GAIN))
                return
            rows.append(h_row)
            innov.append(y)
            rdiag.append(r)
            names.append(name)

        # GNSS velocity (Eq. 2), each fix fused once, carried from its own time to the
        # step time with the measured kinematic acceleration a_ned = R_Eb a + g.
        vel = inp.velocity
        gated = False
        if vel is not None:
            h, hj = ekf.gnss_model(r_eb)
            age = max(0.0, min(inp.t_s - vel.t_s, f.staleness_s))
            acc_ned = r_eb @ accel
            acc_ned[2] += 9.80665
            g_rows = []
            for i, axis in enumerate(("gnss_n", "gnss_e", "gnss_d")):
                z = vel.vel_ned_mps[i]
                if not math.isfinite(z):
                    continue
                r = self.noise.r_gnss[i]
                if vel.accuracy_mps is not None and vel.accuracy_mps > 0:
                    r = max(r, vel.accuracy_mps**2)
                g_rows.append((axis, hj[i], z + acc_ned[i] * age - h[i], r))
            if g_rows:
                y2 = sum(y * y for _, _, y, _ in g_rows)
                s_tr = sum(float(hr @ ekf.P @ hr) + r for _, hr, _, r in g_rows)
                gate = max(f.gnss_gate_min_mps, f.gnss_gate_sigma * math.sqrt(s_tr))
                gated = y2 > gate * gate
                if gated:
                    self.counters.gnss_gated += 1
                for axis, hr, y, r in g_rows:
                    if gated:
                        excluded_rows.append((axis, hr, y, r))
                    else:
                        add(axis, hr, y, r)

        # Model specific force (Eq. 30-32).
        if self.model is not None:
            self._model_rows(inp, float(filt[6]), float(filt[7]), float(filt[8]), accel, add)

        # Zero-sideslip pseudo-measurement.
        if self.r_sideslip is not None:
            add("sideslip", np.array((0.0, 1.0, 0.0, 0.0, 0.0, 0.0)), -float(ekf.x[1]),
                self.r_sideslip)

        if rows:
            h_rows = np.array(rows)
            s_diag = ekf.update(h_rows, np.array(innov), np.array(rdiag))
            for i, nm in enumerate(names):
                diag[nm] = (innov[i], float(s_diag[i]))
        for nm, h_row, y, r in excluded_rows:
            diag[nm] = (y, float(h_row @ ekf.P @ h_row + r))

        if not ekf.is_finite():
            # Never let NaN out: restart from the measurements at the next step.
            self.counters.nonfinite_reset += 1
            self._started_t = None
            return None

        res = self._result(inp, diag, tuple(names), converging)
        res.gnss_gated = gated
        res.heading_change_deg = math.degrees(self._heading_change)
        if self.model is None and res.heading_change_deg < f.kinematic_min_heading_change_deg:
            res.excited = False
            res.valid = False
        return res

    def _model_rows(self, inp, rpm_p, rpm_h, skew, accel, add) -> None:
        m = self.model
        need = []
        if m.hover is not None and inp.hover_rpm is None:
            need.append("hover_rpm")
        if m.propeller is not None and inp.pusher_rpm is None:
            need.append("pusher_rpm")
        if m.wing is not None and self.has_skew_input and inp.skew_rad is None:
            need.append("skew")
        if need:
            for nm in need:
                c = self.counters.model_inputs_missing
                c[nm] = c.get(nm, 0) + 1
            return
        x = self.ekf.x
        pred, jac = m.specific_force(
            (float(x[0]), float(x[1]), float(x[2])), ModelInputs(rpm_p, rpm_h, skew)
        )
        r = self.noise.r_accel_model
        scheduled = self.profile.filter.az_skew_schedule and self.has_skew_input
        gain_z = az_skew_gain(skew) if scheduled else 1.0
        for i, nm in enumerate(("accel_x", "accel_y", "accel_z")):
            if not m.axes[i]:
                continue
            h_row = np.zeros(6)
            h_row[:3] = jac[i]
            add(nm, h_row, float(accel[i] - pred[i]), float(r[i] * (gain_z if i == 2 else 1.0)))

    def _result(self, inp: StepInputs, diag, used, converging) -> StepResult:
        ekf = self.ekf
        va, sig = ekf.airspeed()
        x = ekf.x
        u, v, w = float(x[0]), float(x[1]), float(x[2])
        alpha = math.degrees(math.atan2(w, u)) if (u * u + w * w) > 0.25 else 0.0
        beta = math.degrees(math.asin(max(-1.0, min(1.0, v / va)))) if va > 0.5 else 0.0
        P = ekf.P
        res = StepResult(
            t_s=inp.t_s,
            rx_s=inp.rx_s,
            dt_s=inp.dt_s,
            airspeed_mps=va,
            airspeed_sigma_mps=sig,
            pitot_tas_mps=inp.pitot.tas_mps if inp.pitot is not None else None,
            wind_ned_mps=(float(x[3]), float(x[4]), float(x[5])),
            wind_var=(float(P[3, 3]), float(P[4, 4]), float(P[5, 5])),
            vel_body_mps=(u, v, w),
            alpha_deg=alpha,
            beta_deg=beta,
            converging=converging,
            valid=not converging,
            innovations=diag,
            used=used,
            inputs=inp,
        )
        self._last_result = res
        return res
