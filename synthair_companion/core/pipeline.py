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
from synthair_companion.core.ekf_kernels import warm_up
from synthair_companion.core.frames import dcm_rows, wrap_pi
from synthair_companion.core.synchroniser import StepInputs, Synchroniser
from synthair_companion.core.takeoff import TakeoffDetector
from synthair_companion.models import build_force_model
from synthair_companion.models.force_kernel import pack_params, specific_force_kernel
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


_ACC_LIM, _GYR_LIM, _VEL_LIM = _LIMITS["accel"], _LIMITS["gyro"], _LIMITS["vel"]
_TAS_LIM, _RPM_LIM = _LIMITS["tas"], _LIMITS["rpm"]


def _plausible(s) -> bool:
    """Reject non-finite or physically impossible samples before they reach the state.

    ``abs(v) <= limit`` is False for NaN and infinities, so it is the whole test; the
    sample types are told apart by exact type first (this runs for every sample)."""
    t = type(s)
    if t is S.ImuSample:
        ax, ay, az = s.accel_frd_mps2
        gx, gy, gz = s.gyro_frd_radps
        return (abs(ax) <= _ACC_LIM and abs(ay) <= _ACC_LIM and abs(az) <= _ACC_LIM
                and abs(gx) <= _GYR_LIM and abs(gy) <= _GYR_LIM and abs(gz) <= _GYR_LIM)
    if t is S.AttitudeSample:
        return abs(s.roll_rad) <= 10.0 and abs(s.pitch_rad) <= 10.0 and abs(s.yaw_rad) <= 10.0
    if t is S.VelocitySample:
        vn, ve, vd = s.vel_ned_mps
        return (abs(vn) <= _VEL_LIM and abs(ve) <= _VEL_LIM
                and (math.isnan(vd) or abs(vd) <= _VEL_LIM))
    if t is S.PitotSample:
        return abs(s.tas_mps) <= _TAS_LIM and abs(s.eas_mps) <= _TAS_LIM
    if t is S.RpmSample:
        return abs(s.rpm) <= _RPM_LIM
    if t is S.SkewSample:
        return abs(s.skew_rad) <= 10.0
    return _plausible_any(s)


def _plausible_any(s) -> bool:
    """:func:`_plausible` for subclasses of the sample types (and everything else)."""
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


def _ignore(_s) -> None:
    """Samples the pipeline does not use (static air state, the reference wind)."""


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
        warm_up()  # compile/load the EKF kernels now, not at the first step in flight
        self.model = (
            build_force_model(profile.model, profile.vehicle.mass_kg)
            if self.estimator == "force-model"
            else None
        )
        # the compiled force model (numba), else ForceModel.specific_force_values
        self._fm_params = (
            pack_params(self.model)
            if self.model is not None and specific_force_kernel is not None
            else None
        )
        self._fm_model = self.model  # the model the parameters were packed from
        self._fm_out = np.empty(12)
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
        self._accel_hf_var = [0.0, 0.0, 0.0]
        self._r_gnss = tuple(float(r) for r in self.noise.r_gnss)
        self._r_accel_model = tuple(float(r) for r in self.noise.r_accel_model)
        self._heading_change = 0.0
        self._last_yaw: float | None = None
        self._last_result: StepResult | None = None
        sync = self.sync
        self._handlers = {
            S.AttitudeSample: sync.attitude_sample,
            S.VelocitySample: self._velocity_sample,
            S.PitotSample: sync.pitot_sample,
            S.RpmSample: sync.rpm_sample,
            S.SkewSample: sync.skew_sample,
            S.LandedSample: self.takeoff.landed,
            S.AltitudeSample: self.takeoff.altitude,
            S.AirSample: _ignore,
            S.ReferenceWindSample: _ignore,
        }

    # ------------------------------------------------------------------ entry point
    def feed(self, s: S.Sample) -> StepResult | None:
        if not _plausible(s):
            self.counters.rejected_samples += 1
            return None
        return self.feed_plausible(s)

    def feed_plausible(self, s: S.Sample) -> StepResult | None:
        """:meth:`feed` for a sample that already passed the plausibility check (the
        monitored pipeline checks first): one dispatch on the exact sample type."""
        t = type(s)
        if t is S.ImuSample:
            inputs = self.sync.imu_sample(s)
            if inputs is None:
                return None
            return self._step(inputs)
        h = self._handlers.get(t)
        if h is not None:
            h(s)
            return None
        return self._feed_any(s)

    def _velocity_sample(self, s: S.VelocitySample) -> None:
        self.sync.velocity_sample(s)
        self.takeoff.velocity(s)

    def _feed_any(self, s: S.Sample) -> StepResult | None:
        """The isinstance dispatch, for subclasses of the sample types."""
        sync = self.sync
        if isinstance(s, S.ImuSample):
            inputs = sync.imu_sample(s)
            if inputs is None:
                return None
            return self._step(inputs)
        if isinstance(s, S.AttitudeSample):
            sync.attitude_sample(s)
        elif isinstance(s, S.VelocitySample):
            self._velocity_sample(s)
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
        # The per-step hot path: scalar Python for the 3-vectors and the structured
        # rows, the 6x6 algebra in the EKF kernels (see ekf_kernels). Every number is
        # the same as the straightforward numpy formulation up to summation order
        # (tests/test_hot_path_equivalence.py).
        if not self.takeoff.in_air:
            self._started_t = None
            return None
        if inp.attitude is None:
            self.counters.steps_without_attitude += 1
            return None
        f = self.profile.filter
        roll, pitch, yaw = inp.attitude
        r_eb = dcm_rows(roll, pitch, yaw)
        if (
            self._started_t is None
            or (self._last_step_t is not None and inp.t_s - self._last_step_t > f.reinit_gap_s)
        ):
            self._start(inp, np.array(r_eb))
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
        rx, ry, rz = inp.accel
        gx, gy, gz = inp.gyro
        filt = self._prefilter.filter_values(
            [float(rx), float(ry), float(rz), float(gx), float(gy), float(gz),
             float(rpm_p), float(rpm_h), float(skew)], inp.dt_s)
        ax, ay, az = filt[0], filt[1], filt[2]
        gyro = (filt[3], filt[4], filt[5])

        ekf = self.ekf
        converging = inp.t_s - self._started_t < f.quick_convergence_s
        if f.adaptive_accel_noise:
            # Vibration-aware process noise: the high-frequency part the prefilter
            # removes shows how noisy the accelerometer is right now (rotors in hover,
            # turbulence). Its variance [(m/s^2)^2] times the reference step
            # 1/reference_rate_hz is a velocity variance per reference step, the unit of
            # q_accel; it floors the configured value.
            a = min(inp.dt_s / ACCEL_NOISE_TAU_S, 1.0)
            hv = self._accel_hf_var
            for i, hf in enumerate((rx - ax, ry - ay, rz - az)):
                hv[i] += a * (hf * hf - hv[i])
            ref = self.noise.reference_rate_hz
            ekf.accel_var_floor = (hv[0] / ref, hv[1] / ref, hv[2] / ref)
        ekf.predict(inp.dt_s, (ax, ay, az), gyro, r_eb,
                    f.quick_convergence_gain if converging else 1.0)

        rows: list[list[float]] = []
        innov: list[float] = []
        rdiag: list[float] = []
        names: list[str] = []
        diag: dict[str, tuple[float, float]] = {}
        excluded_rows: list[tuple[str, list[float], float, float]] = []
        exclude = self.exclude

        def add(name: str, h_row: list[float], y: float, r: float) -> None:
            if exclude and (
                name in exclude or (name.startswith("gnss") and "gnss" in exclude)
            ):
                excluded_rows.append((name, h_row, y, r * EXCLUDED_R_GAIN))
                return
            rows.append(h_row)
            innov.append(y)
            rdiag.append(r)
            names.append(name)

        u, v, w, mu_n, mu_e, mu_d = ekf.x.tolist()
        # GNSS velocity (Eq. 2): h = R_Eb [u v w]^T + mu, H = [R_Eb, I]; each fix fused
        # once, carried from its own time to the step time with the measured kinematic
        # acceleration a_ned = R_Eb a + g.
        vel = inp.velocity
        gated = False
        if vel is not None:
            age = max(0.0, min(inp.t_s - vel.t_s, f.staleness_s))
            acc = vel.accuracy_mps
            g_rows = []
            for i, (axis, mu) in enumerate((("gnss_n", mu_n), ("gnss_e", mu_e),
                                            ("gnss_d", mu_d))):
                z = vel.vel_ned_mps[i]
                if not math.isfinite(z):
                    continue
                r = self._r_gnss[i]
                if acc is not None and acc > 0:
                    r = max(r, acc**2)
                r0, r1, r2 = r_eb[i]
                acc_i = r0 * ax + r1 * ay + r2 * az
                if i == 2:
                    acc_i += 9.80665
                h_row = [r0, r1, r2, 0.0, 0.0, 0.0]
                h_row[3 + i] = 1.0
                g_rows.append((axis, h_row, z + acc_i * age - (r0 * u + r1 * v + r2 * w + mu),
                               r))
            if g_rows:
                y2 = sum(y * y for _, _, y, _ in g_rows)
                hpht = ekf.innovation_variance(np.array([hr for _, hr, _, _ in g_rows]),
                                               0.0).tolist()
                s_tr = sum(q + r for q, (_, _, _, r) in zip(hpht, g_rows, strict=True))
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
            self._model_rows(inp, filt[6], filt[7], filt[8], (ax, ay, az), (u, v, w), add)

        # Zero-sideslip pseudo-measurement.
        if self.r_sideslip is not None:
            add("sideslip", [0.0, 1.0, 0.0, 0.0, 0.0, 0.0], -v, self.r_sideslip)

        if rows:
            # one array [H | y | r] (m x 8): a single conversion instead of three
            for i, hr in enumerate(rows):
                hr.append(innov[i])
                hr.append(rdiag[i])
            s_diag = ekf.update_packed(np.array(rows)).tolist()
            for i, nm in enumerate(names):
                diag[nm] = (innov[i], s_diag[i])
        if excluded_rows:
            q = ekf.innovation_variance(np.array([hr for _, hr, _, _ in excluded_rows]), 0.0)
            for (nm, _, y, r), qi in zip(excluded_rows, q.tolist(), strict=True):
                diag[nm] = (y, qi + r)

        out = ekf.outputs()
        if not out[2]:
            # Never let NaN out: restart from the measurements at the next step.
            self.counters.nonfinite_reset += 1
            self._started_t = None
            return None

        res = self._result(inp, diag, tuple(names), converging, out)
        res.gnss_gated = gated
        res.heading_change_deg = math.degrees(self._heading_change)
        if self.model is None and res.heading_change_deg < f.kinematic_min_heading_change_deg:
            res.excited = False
            res.valid = False
        return res

    def _model_rows(self, inp, rpm_p, rpm_h, skew, accel, vel_body, add) -> None:
        """Eq. 30-32: a_m = F(u, v, w, inputs) / m per fused body axis, H = [dF/dv / m, 0]."""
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
        if self._fm_params is not None and m is self._fm_model:
            out = self._fm_out
            specific_force_kernel(self._fm_params, *vel_body, rpm_p, rpm_h, skew, out)
            o = out.tolist()
            pred, jac = o[:3], (o[3:6], o[6:9], o[9:12])
        else:
            pred, jac = m.specific_force_values(*vel_body, rpm_p, rpm_h, skew)
        r = self._r_accel_model
        scheduled = self.profile.filter.az_skew_schedule and self.has_skew_input
        gain_z = az_skew_gain(skew) if scheduled else 1.0
        for i, nm in enumerate(("accel_x", "accel_y", "accel_z")):
            if not m.axes[i]:
                continue
            j = jac[i]
            add(nm, [j[0], j[1], j[2], 0.0, 0.0, 0.0], accel[i] - pred[i],
                r[i] * (gain_z if i == 2 else 1.0))

    def _result(self, inp: StepInputs, diag, used, converging, out=None) -> StepResult:
        """``out``: ``AirDataEkf.outputs()`` of this step (computed if not given)."""
        va, sig, _, u, v, w, mu_n, mu_e, mu_d, p33, p44, p55 = (
            out if out is not None else self.ekf.outputs())
        alpha = math.degrees(math.atan2(w, u)) if (u * u + w * w) > 0.25 else 0.0
        beta = math.degrees(math.asin(max(-1.0, min(1.0, v / va)))) if va > 0.5 else 0.0
        res = StepResult(
            t_s=inp.t_s,
            rx_s=inp.rx_s,
            dt_s=inp.dt_s,
            airspeed_mps=va,
            airspeed_sigma_mps=sig,
            pitot_tas_mps=inp.pitot.tas_mps if inp.pitot is not None else None,
            wind_ned_mps=(mu_n, mu_e, mu_d),
            wind_var=(p33, p44, p55),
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
