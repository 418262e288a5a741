"""The one pipeline: samples in, estimates out (synchronise -> prefilter -> EKF).

Used unchanged by ``synthair process``, the daemon and the simulator tests. It never
reads the clock: time comes from the samples only. Monitors (fault detection) hook
in through ``StepResult`` (innovations) and ``exclude`` (measurements to leave out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from synthair_companion.compiled import direct
from synthair_companion.core import samples as S
from synthair_companion.core.butterworth import AdaptiveButter2, Butter2
from synthair_companion.core.ekf import AirDataEkf, Noise
from synthair_companion.core.ekf_kernels import warm_up
from synthair_companion.core.excitation import CourseSpan
from synthair_companion.core.frames import Mat3, dcm_rows
from synthair_companion.core.step_kernel import (
    ALPHA_AT,
    CONSTS,
    FLOOR_AT,
    N_CHANNELS,
    N_CONSTS,
    OUTPUTS_AT,
    RESULT_SIZE,
    step_kernel,
)
from synthair_companion.core.synchroniser import StepInputs, Synchroniser
from synthair_companion.core.takeoff import TakeoffDetector
from synthair_companion.models import build_force_model
from synthair_companion.models.force_kernel import (
    N_PARAMS,
    pack_params,
    specific_force_kernel,
)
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
_C_SIDESLIP = CONSTS["r_sideslip"]

#: The vertical wind's initial variance relative to the horizontal one: vertical wind
#: is close to zero (the paper gives it a Q ten times smaller), so (0.5 m/s)^2 for 25.
VERTICAL_WIND_P0_FRACTION = 0.01
#: Time constant of the running accelerometer-noise estimate [s].
ACCEL_NOISE_TAU_S = 2.0

MEAS_NAMES = ("gnss_n", "gnss_e", "gnss_d", "accel_x", "accel_y", "accel_z", "sideslip")
_GNSS_AXES = MEAS_NAMES[:3]
_MODEL_AXES = MEAS_NAMES[3:6]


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
    if t in _TIME_ONLY:
        return math.isfinite(s.t_s)
    return _plausible_any(s)


#: Sample types checked for a finite time only (what ``_plausible_any`` ends with for
#: them, without its chain of isinstance tests: these come at 20-40 % of the IMU rate).
_TIME_ONLY = frozenset((S.AirSample, S.AltitudeSample, S.LandedSample,
                        S.ReferenceWindSample))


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


def _model_inputs_missing(m, inp: StepInputs, has_skew_input: bool) -> bool:
    """A model component's input has no fresh value this step (no model rows then)."""
    return ((m.hover is not None and inp.hover_rpm is None)
            or (m.propeller is not None and inp.pusher_rpm is None)
            or (m.wing is not None and has_skew_input and inp.skew_rad is None))


def _exclusion_bits(exclude: set[str]) -> int:
    """``step_kernel``'s exclusion mask: bit k for MEAS_NAMES[k] (``"gnss"``: all 3)."""
    gnss = "gnss" in exclude
    return sum(1 << k for k, nm in enumerate(MEAS_NAMES)
               if nm in exclude or (gnss and nm.startswith("gnss")))


def _ignore(_s) -> None:
    """Samples the pipeline does not use (static air state, the reference wind)."""


#: Eq. 38's a_z covariance gain at and below 60 deg of skew.
AZ_GAIN_HOVER = 100.0


def az_skew_gain(skew_rad: float) -> float:
    """Paper Eq. 38: a_z covariance gain 10^2 up to 60 deg skew, log-linear to 1 at 70."""
    lam = math.degrees(skew_rad)
    if lam <= 60.0:
        return 100.0
    if lam < 70.0:
        return 10.0 ** (-2.0 * (lam - 70.0) / (70.0 - 60.0))
    return 1.0


def model_bias_gain(skew_rad: float) -> float:
    """g(Lambda) = sin^2(Lambda): how much of the model-bias state b_i [m/s^2] enters
    a_i = F_i / m + g b_i. The bias stands for the error of the forward-flight terms
    (pusher thrust, wing and fuselage drag, Eq. 7, 13, 27-29), so it is scaled like the
    wing terms' own skew factor sin^2(Lambda): full in forward flight (90 deg), zero in
    hover (0 deg), where the hover rotors' terms (Eq. 14-16), with errors of their own
    and a weak airspeed sensitivity (dF_x/du = K_hover,x / m = -0.12 1/s on the VSQP),
    would make a bias and the airspeed indistinguishable. Vehicles without a skew input
    have a fixed 90 deg: g = 1. (The compiled step computes the same s * s.)"""
    s = math.sin(skew_rad)
    return s * s


class SampleFront:
    """The sample side of the pipeline: routes each plausible sample to the
    synchroniser or the takeoff detector and returns the inputs of a filter step when
    an IMU sample completes one.

    It reads nothing of the filter or the monitors, so what it returns is a function
    of the sample stream alone: the offline edge may run it in another process than
    the filter (``offline.py``) and get the same steps.
    """

    def __init__(self, profile: Profile):
        f = profile.filter
        self.sync = Synchroniser(f.rate_hz, f.staleness_s, f.max_gap_s)
        self.takeoff = TakeoffDetector(profile.takeoff)
        self._bind()

    def _bind(self) -> None:
        sync, takeoff = self.sync, self.takeoff
        self._handlers = {
            S.AttitudeSample: sync.attitude_sample,
            S.VelocitySample: self._velocity_sample,
            S.PitotSample: sync.pitot_sample,
            S.RpmSample: sync.rpm_sample,
            S.SkewSample: sync.skew_sample,
            S.LandedSample: takeoff.landed,
            S.AltitudeSample: takeoff.altitude,
            S.AirSample: _ignore,
            S.ReferenceWindSample: _ignore,
        }

    def __getstate__(self) -> tuple[Synchroniser, TakeoffDetector]:
        # the handlers are bound methods of these two: rebuilt on unpickling
        return self.sync, self.takeoff

    def __setstate__(self, state: tuple[Synchroniser, TakeoffDetector]) -> None:
        self.sync, self.takeoff = state
        self._bind()

    def feed(self, s: S.Sample) -> StepInputs | None:
        """One plausible sample (see :func:`_plausible`); one dispatch on its exact type."""
        if type(s) is S.ImuSample:
            return self.sync.imu_sample(s)
        h = self._handlers.get(type(s))
        if h is not None:
            h(s)
            return None
        return self._feed_any(s)

    def _velocity_sample(self, s: S.VelocitySample) -> None:
        self.sync.velocity_sample(s)
        self.takeoff.velocity(s)

    def _feed_any(self, s: S.Sample) -> StepInputs | None:
        """The isinstance dispatch, for subclasses of the sample types."""
        sync = self.sync
        if isinstance(s, S.ImuSample):
            return sync.imu_sample(s)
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
    #: how far the ground course has swept since the filter started [deg] (excitation)
    course_change_deg: float = 0.0
    #: the estimate is observable: a force model, or enough course change (kinematic)
    excited: bool = True
    #: the model-bias states [m/s^2] (Pipeline.bias_axes order; empty without them)
    model_bias_mps2: tuple[float, ...] = ()
    #: the gust states [m/s] (Pipeline.gust_axes order; empty without them); the
    #: wind is wind_ned_mps (the mean) plus these
    gust_ned_mps: tuple[float, ...] = ()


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
        self.front = SampleFront(profile)
        n = profile.noise
        self.noise = Noise(
            q_accel=np.array(n.q_accel), q_gyro=np.array(n.q_gyro), q_wind=np.array(n.q_wind),
            r_gnss=np.array(n.r_gnss), r_accel_model=np.array(n.r_accel_model),
            r_sideslip=n.r_sideslip, reference_rate_hz=n.reference_rate_hz,
            q_model_bias=None if n.q_model_bias is None else np.array(n.q_model_bias),
            gust_sigma_mps=n.gust_sigma_mps or 0.0, gust_length_m=n.gust_length_m,
            gust_min_speed_mps=n.gust_min_speed_mps,
        )
        self.model = (
            build_force_model(profile.model, profile.vehicle.mass_kg)
            if self.estimator == "force-model"
            else None
        )
        # model-bias states (opt-in per profile): the fused model axes with a nonzero
        # q_model_bias; none for the kinematic estimator
        self.bias_axes: tuple[int, ...] = ()
        if self.model is not None and n.q_model_bias is not None:
            self.bias_axes = tuple(i for i in range(3)
                                   if self.model.axes[i] and n.q_model_bias[i] > 0.0)
        # horizontal gust states (opt-in, NoiseSection.gust_sigma_mps): only the force
        # model sees a gust, so none for the kinematic estimator
        self.gust_axes: tuple[int, ...] = (
            (0, 1) if self.model is not None and n.gust_sigma_mps is not None else ())
        self.ekf = AirDataEkf(self.noise, self.bias_axes, self.gust_axes)
        warm_up()  # compile/load the EKF kernels now, not at the first step in flight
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
        self._sideslip_on = True  # wing-borne as of the step's prior (_step)
        # zero-vertical-wind pseudo-measurement mu_d = 0 (NoiseSection.r_vertical_wind),
        # fused as its own scalar update at the start of each step
        self._vw = (
            (np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 1.0] + [0.0] * (self.ekf.n - 6)]),
             np.zeros(1), np.array([n.r_vertical_wind]))
            if n.r_vertical_wind is not None else None
        )
        self._r_vw = n.r_vertical_wind
        self.fixed_skew = profile.fixed_skew_rad()
        self.has_skew_input = profile.has_skew_input
        self.counters = PipelineCounters()
        # H entries of the model-bias and gust states, and each GNSS axis's gust state
        self._extra_zeros = (0.0,) * (self.ekf.n - 6)
        self._gust_states = tuple(self.ekf.gust_state(i) for i in range(3))
        #: Measurement names a monitor has excluded (see MEAS_NAMES; "gnss" = all 3).
        self.exclude: set[str] = set()
        self._started_t: float | None = None
        self._last_step_t: float | None = None
        self._prefilter = AdaptiveButter2(9, f.prefilter_hz, MAX_CUTOFF_FRACTION)
        #: running variance of the accelerometer's high-frequency part (per axis)
        self._accel_hf_var = np.zeros(3)
        self._r_gnss = tuple(float(r) for r in self.noise.r_gnss)
        self._r_accel_model = tuple(float(r) for r in self.noise.r_accel_model)
        self._course = CourseSpan()
        self._last_result: StepResult | None = None
        self._rotation: tuple[StepInputs | None, Mat3 | None] = (None, None)
        # the compiled filter step's buffers and constants (step_kernel)
        self._kernel_result = np.zeros(RESULT_SIZE)
        self._fm_dummy = np.zeros(N_PARAMS)  # for a pipeline without a force model
        self._consts_key: tuple | None = None
        self._consts = np.zeros(N_CONSTS)
        self._pf_bound: Butter2 | None = None  # the prefilter design _pf_coef is of
        self._pf_coef = np.zeros(N_CHANNELS)

    # ------------------------------------------------------------------ entry point
    @property
    def sync(self) -> Synchroniser:
        return self.front.sync

    @property
    def takeoff(self) -> TakeoffDetector:
        return self.front.takeoff

    def feed(self, s: S.Sample) -> StepResult | None:
        if not _plausible(s):
            self.counters.rejected_samples += 1
            return None
        return self.feed_plausible(s)

    def feed_plausible(self, s: S.Sample) -> StepResult | None:
        """:meth:`feed` for a sample that already passed the plausibility check (the
        monitored pipeline checks first)."""
        front = self.front
        inputs = front.feed(s)
        if inputs is None:
            return None
        return self._step(inputs, front.takeoff.in_air, front.sync.last_velocity)

    def step(self, inputs: StepInputs, in_air: bool,
             last_velocity: S.VelocitySample | None) -> StepResult | None:
        """The filter side of :meth:`feed`: one step from the inputs the front produced,
        with the takeoff detector's verdict and the synchroniser's latest velocity at
        that moment. ``feed`` is ``front.feed`` followed by this; the offline edge may
        run the front elsewhere and call this with what it sent."""
        return self._step(inputs, in_air, last_velocity)

    def rotation(self, inputs: StepInputs) -> Mat3:
        """R_Eb of ``inputs.attitude`` (rows): the monitors need the rotation of each
        step the filter just took, which it has already computed."""
        last, r_eb = self._rotation
        return r_eb if last is inputs else dcm_rows(*inputs.attitude)

    @property
    def running(self) -> bool:
        return self._started_t is not None

    @property
    def last_result(self) -> StepResult | None:
        return self._last_result

    # ------------------------------------------------------------------ one step
    def _start(self, inp: StepInputs, r_eb: np.ndarray,
               vel: S.VelocitySample | None) -> None:
        f = self.profile.filter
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
        self.ekf.initialise(v0, f.p0_velocity, wind_var, f.p0_model_bias)
        if self._started_t is not None:
            self.counters.reinitialisations += 1
        self._started_t = inp.t_s
        self._course.reset()
        self._prefilter.reset()

    def _step(self, inp: StepInputs, in_air: bool,
              last_velocity: S.VelocitySample | None) -> StepResult | None:
        # The per-step hot path: scalar Python for the 3-vectors and the structured
        # rows, the 6x6 algebra in the EKF kernels (see ekf_kernels). Every number is
        # the same as the straightforward numpy formulation up to summation order
        # (tests/acceptance/test_hot_path_equivalence.py).
        if not in_air:
            self._started_t = None
            return None
        if inp.attitude is None:
            self.counters.steps_without_attitude += 1
            return None
        f = self.profile.filter
        t = inp.t_s
        roll, pitch, yaw = inp.attitude
        r_eb = dcm_rows(roll, pitch, yaw)
        self._rotation = (inp, r_eb)
        compiled = self._can_compile()
        vertical_wind = False  # the compiled step fuses the vertical-wind prior itself
        if (
            self._started_t is None
            or (self._last_step_t is not None and t - self._last_step_t > f.reinit_gap_s)
        ):
            self._start(inp, np.array(r_eb), last_velocity)
        elif self._vw is not None and not self._vertical_observed(inp):
            # vertical wind is close to zero (mu_d = 0 with variance r_vertical_wind)
            # where nothing else separates w from mu_d: fused here, after the last
            # step's outputs, it is the same prior for every step and leaves the step's
            # own update untouched (the compiled step fuses it first thing)
            if compiled:
                vertical_wind = True
            else:
                h_vw, y_vw, r_vw = self._vw
                y_vw[0] = -float(self.ekf.x[5])
                self.ekf.update(h_vw, y_vw, r_vw)
        self._last_step_t = t
        # Excitation (Borup et al. Section V: the kinematic wind estimate converges only
        # under persistence of excitation): how far the ground course has swept since
        # the filter started (core/excitation.py).
        if inp.velocity is not None:
            vel_ned = inp.velocity.vel_ned_mps
            self._course.update(vel_ned[0], vel_ned[1])

        # Prefilter (paper Section V): accel, gyro and the model inputs alike.
        rpm_p = inp.pusher_rpm if inp.pusher_rpm is not None else 0.0
        rpm_h = inp.hover_rpm if inp.hover_rpm is not None else 0.0
        skew = inp.skew_rad if inp.skew_rad is not None else self.fixed_skew
        raw = (*inp.accel, *inp.gyro, rpm_p, rpm_h, skew)
        converging = t - self._started_t < f.quick_convergence_s
        wind_q_gain = f.quick_convergence_gain if converging else 1.0
        if f.sideslip_min_airspeed_mps > 0.0:
            u, v, w = self.ekf.x[:3].tolist()
            self._sideslip_on = u * u + v * v + w * w >= f.sideslip_min_airspeed_mps ** 2
        if compiled:
            names, diag, gated, out, flow = self._filter_compiled(inp, r_eb, wind_q_gain, raw,
                                                                  vertical_wind)
        else:
            names, diag, gated, out = self._filter(inp, r_eb, wind_q_gain, raw)
            flow = None
        if not out[2]:
            # Never let NaN out: restart from the measurements at the next step.
            self.counters.nonfinite_reset += 1
            self._started_t = None
            return None

        res = self._result(inp, diag, names, converging, out, flow)
        res.gnss_gated = gated
        res.course_change_deg = self._course.span_deg
        if self.model is None and res.course_change_deg < f.kinematic_min_course_change_deg:
            res.excited = False
            res.valid = False
        return res

    def _filter(self, inp: StepInputs, r_eb: Mat3, wind_q_gain: float, raw: tuple
                ) -> tuple[tuple[str, ...], dict[str, tuple[float, float]], bool, list]:
        """The numeric body of a step: prefilter the raw accel, gyro, RPMs and skew,
        track the vibration noise, predict, then :meth:`_measure`.
        :meth:`_filter_compiled` is the same in one compiled call (``step_kernel``):
        a change here needs the same change there (tests/acceptance/test_compiled_paths.py)."""
        dt = inp.dt_s
        ax, ay, az, fgx, fgy, fgz, rpm_pf, rpm_hf, skew_f = self._prefilter.filter_values(
            [float(v) for v in raw], dt)
        if self.profile.filter.adaptive_accel_noise:
            rx, ry, rz = raw[:3]
            self._track_accel_noise(dt, rx - ax, ry - ay, rz - az)
        self.ekf.predict(dt, (ax, ay, az), (fgx, fgy, fgz), r_eb, wind_q_gain)
        return self._measure(inp, r_eb, ax, ay, az, rpm_pf, rpm_hf, skew_f)

    def _measure(self, inp: StepInputs, r_eb: Mat3, ax: float, ay: float, az: float,
                 rpm_p: float, rpm_h: float, skew: float
                 ) -> tuple[tuple[str, ...], dict[str, tuple[float, float]], bool, list]:
        """The measurement update of a step: the rows (GNSS, model specific force,
        zero sideslip; prefiltered inputs), the fusion of those not excluded, the EKF
        outputs. Returns (fused names, name -> (innovation, its variance), GNSS fix
        gated, ``AirDataEkf.outputs()``)."""
        ekf = self.ekf
        u, v, w, mu_n, mu_e, mu_d = ekf.x[:6].tolist()
        # candidate rows (name, H row, innovation, R), in fusion order; rows of a gated
        # GNSS fix go straight to ``excluded``
        rows: list[tuple[str, list[float], float, float]] = []
        excluded: list[tuple[str, list[float], float, float]] = []
        gated = False
        if inp.velocity is not None:
            gated = self._gnss_rows(inp, r_eb, ax, ay, az, u, v, w, (mu_n, mu_e, mu_d),
                                    rows, excluded)
        # Model specific force (Eq. 30-32).
        if self.model is not None:
            self._model_rows(inp, rpm_p, rpm_h, skew, (ax, ay, az), (u, v, w), rows)
        # Zero-sideslip pseudo-measurement, wing-borne only (FilterSection).
        if self.r_sideslip is not None and self._sideslip_on:
            rows.append(("sideslip", [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, *self._extra_zeros], -v,
                         self.r_sideslip))
        names, diag = self._update(rows, excluded)
        return names, diag, gated, ekf.outputs()

    def _can_compile(self) -> bool:
        """The compiled filter step applies: numba, the filter's own EKF class and the
        compiled force model (tests swap in reference implementations)."""
        return (step_kernel is not None and type(self.ekf) is AirDataEkf
                and (self.model is None
                     or (self._fm_params is not None and self.model is self._fm_model)))

    def _filter_compiled(self, inp: StepInputs, r_eb: Mat3, wind_q_gain: float, raw: tuple,
                         vertical_wind: bool
                         ) -> tuple[tuple[str, ...], dict[str, tuple[float, float]], bool,
                                    list, tuple[float, float]]:
        """:meth:`_filter` by ``step_kernel.step_kernel`` (the same operations in the
        same order on the same kernels), after the zero-vertical-wind prior if
        ``vertical_wind`` (the update ``_step`` makes on the Python path); also returns
        the flow angles of :meth:`_result`. Python keeps the prefilter's rate learning,
        the missing-input check and the exclusions."""
        ekf = self.ekf
        dt = inp.dt_s
        bf = self._prefilter.design(dt)
        pf_on = bf.enabled
        if pf_on:
            if bf is not self._pf_bound:
                self._pf_bound, self._pf_coef = bf, np.array(bf._c)
            z1, z2 = bf.state_arrays()
        else:
            z1 = z2 = self._pf_coef
        adaptive = self.profile.filter.adaptive_accel_noise
        fl0 = fl1 = fl2 = math.nan  # no floor, or (adaptive) the kernel sets it
        if not adaptive and ekf.accel_var_floor is not None:
            fl0, fl1, fl2 = (float(v) for v in ekf.accel_var_floor)
        m = self.model
        do_model = m is not None
        if do_model and _model_inputs_missing(m, inp, self.has_skew_input):
            self._count_missing_inputs(inp)
            do_model = False
        vel = inp.velocity
        zn = ze = zd = age = acc_sq = 0.0
        have_acc = False
        if vel is not None:
            age = max(0.0, min(inp.t_s - vel.t_s, self.profile.filter.staleness_s))
            zn, ze, zd = vel.vel_ned_mps
            acc = vel.accuracy_mps
            have_acc = acc is not None and acc > 0
            if have_acc:
                acc_sq = float(acc**2)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r_eb
        rx, ry, rz, rgx, rgy, rgz, rrp, rrh, rsk = raw
        res = self._kernel_result
        consts = self._kernel_consts()
        consts[_C_SIDESLIP] = (self.r_sideslip if self.r_sideslip is not None
                               and self._sideslip_on else -1.0)
        # (float() where a sample or a test may hold an int: the kernel's one compiled
        # signature has floats there, see step_kernel.direct)
        direct(step_kernel)(
            ekf.x, ekf.P, consts,
            self._fm_params if m is not None else self._fm_dummy, self._fm_out, res,
            vertical_wind, float(self._vw[2][0]) if vertical_wind else 0.0,
            z1, z2, self._accel_hf_var, self._pf_coef, pf_on, bf.primed, adaptive,
            fl0, fl1, fl2, float(dt), wind_q_gain, rx, ry, rz, rgx, rgy, rgz,
            float(rrp), float(rrh), float(rsk),
            r00, r01, r02, r10, r11, r12, r20, r21, r22,
            vel is not None, float(zn), float(ze), float(zd), have_acc, acc_sq, float(age),
            do_model, bool(self.profile.filter.az_skew_schedule and self.has_skew_input),
            _exclusion_bits(self.exclude) if self.exclude else 0)
        o = res.tolist()
        if pf_on:
            bf.primed = True
        if adaptive and o[0] == 0.0:
            ekf.accel_var_floor = (o[FLOOR_AT], o[FLOOR_AT + 1], o[FLOOR_AT + 2])
        return (*self._read_kernel_result(o), (o[ALPHA_AT], o[ALPHA_AT + 1]))

    def _kernel_consts(self) -> np.ndarray:
        """The kernel's constants (``step_kernel.CONSTS``), rebuilt if what they come
        from was replaced (the EKF, its noise, the sideslip variance, the model axes)."""
        ekf = self.ekf
        key = self._consts_key
        axes = self.model.axes if self.model is not None else (False, False, False)
        if (key is None or key[0] is not ekf or key[1] is not ekf.noise
                or key[2] != self.r_sideslip or key[3] != axes):
            f = self.profile.filter
            self._consts = np.array((
                *self._r_gnss, f.gnss_gate_min_mps, f.gnss_gate_sigma, *self._r_accel_model,
                *(1.0 if a else 0.0 for a in axes),
                -1.0 if self.r_sideslip is None else self.r_sideslip, EXCLUDED_R_GAIN,
                *ekf._qa_diag, *ekf._qg_diag, *ekf._qw_diag, ekf._ref_hz,
                self.noise.reference_rate_hz, ACCEL_NOISE_TAU_S,
                *(float(ekf.bias_state(i)) for i in range(3)), *ekf._qb_diag,
                *(float(ekf.gust_state(i)) for i in range(3)), *ekf._gust_prm), dtype=float)
            assert len(self._consts) == N_CONSTS
            self._consts_key = (ekf, ekf.noise, self.r_sideslip, axes)
        return self._consts

    def _read_kernel_result(self, o: list[float]
                            ) -> tuple[tuple[str, ...], dict[str, tuple[float, float]], bool,
                                       list]:
        if o[0] != 0.0:
            if o[0] == 2.0:
                raise ValueError("math domain error")  # math.sqrt on the Python path
            raise np.linalg.LinAlgError("singular innovation covariance")  # (1 or 3)
        gated = o[1] != 0.0
        if gated:
            self.counters.gnss_gated += 1
        nf, ne = int(o[2]), int(o[3])
        diag: dict[str, tuple[float, float]] = {}
        names = []
        k = 4
        for _ in range(nf):
            nm = MEAS_NAMES[int(o[k])]
            diag[nm] = (o[k + 1], o[k + 2])
            names.append(nm)
            k += 3
        for _ in range(ne):
            diag[MEAS_NAMES[int(o[k])]] = (o[k + 1], o[k + 2])
            k += 3
        return tuple(names), diag, gated, o[OUTPUTS_AT:ALPHA_AT]

    def _track_accel_noise(self, dt: float, hx: float, hy: float, hz: float) -> None:
        """Vibration-aware process noise: the high-frequency part the prefilter removes
        (``hx, hy, hz``) shows how noisy the accelerometer is right now (rotors in hover,
        turbulence). Its variance [(m/s^2)^2] times the reference step
        1/reference_rate_hz is a velocity variance per reference step, the unit of
        q_accel; it floors the configured value."""
        a = min(dt / ACCEL_NOISE_TAU_S, 1.0)
        hv = self._accel_hf_var
        h0, h1, h2 = hv.tolist()
        h0 += a * (hx * hx - h0)
        h1 += a * (hy * hy - h1)
        h2 += a * (hz * hz - h2)
        hv[0], hv[1], hv[2] = h0, h1, h2
        ref = self.noise.reference_rate_hz
        self.ekf.accel_var_floor = (h0 / ref, h1 / ref, h2 / ref)

    def _gnss_rows(self, inp: StepInputs, r_eb, ax: float, ay: float, az: float,
                   u: float, v: float, w: float, mu: tuple[float, float, float],
                   rows: list, excluded: list) -> bool:
        """GNSS velocity (Eq. 2): h = R_Eb [u v w]^T + mu (+ g_i with a gust state on
        the axis, H 1 there), H = [R_Eb, I]; each fix fused
        once, carried from its own time to the step time with the measured kinematic
        acceleration a_ned = R_Eb a + g. A fix whose innovation fails the outlier gate
        is reported, not fused (its rows go to ``excluded``); returns whether it did."""
        f = self.profile.filter
        vel = inp.velocity
        age = max(0.0, min(inp.t_s - vel.t_s, f.staleness_s))
        acc = vel.accuracy_mps
        g_rows = []
        for i, axis in enumerate(_GNSS_AXES):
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
            h_row = [r0, r1, r2, 0.0, 0.0, 0.0, *self._extra_zeros]
            h_row[3 + i] = 1.0
            wind_i = mu[i]
            gi = self._gust_states[i]
            if gi >= 0:  # the wind is mean + gust
                h_row[gi] = 1.0
                wind_i += float(self.ekf.x[gi])
            g_rows.append((axis, h_row, z + acc_i * age - (r0 * u + r1 * v + r2 * w + wind_i),
                           r))
        if not g_rows:
            return False
        y2 = sum(y * y for _, _, y, _ in g_rows)
        hpht = self.ekf.innovation_variance(np.array([hr for _, hr, _, _ in g_rows]),
                                            0.0).tolist()
        s_tr = sum(q + r for q, (_, _, _, r) in zip(hpht, g_rows, strict=True))
        gate = max(f.gnss_gate_min_mps, f.gnss_gate_sigma * math.sqrt(s_tr))
        gated = y2 > gate * gate
        if gated:
            self.counters.gnss_gated += 1
            excluded.extend(g_rows)
        else:
            rows.extend(g_rows)
        return gated

    def _update(self, rows: list, excluded: list) -> tuple[tuple[str, ...], dict]:
        """Fuse the candidate rows a monitor has not excluded (Eq. 53-57); the excluded
        ones are reported with their innovation variance, R inflated. Returns the fused
        names and name -> (innovation, innovation variance), fused ones first."""
        exclude = self.exclude
        if exclude:
            fused = []
            for row in rows:
                name = row[0]
                if name in exclude or (name.startswith("gnss") and "gnss" in exclude):
                    excluded.append((name, row[1], row[2], row[3] * EXCLUDED_R_GAIN))
                else:
                    fused.append(row)
            rows = fused
        diag: dict[str, tuple[float, float]] = {}
        ekf = self.ekf
        if rows:
            # one array [H | y | r] (m x 8): a single conversion instead of three
            s_diag = ekf.update_packed(np.array([[*hr, y, r] for _, hr, y, r in rows])).tolist()
            for (nm, _, y, _), sd in zip(rows, s_diag, strict=True):
                diag[nm] = (y, sd)
        if excluded:
            q = ekf.innovation_variance(np.array([hr for _, hr, _, _ in excluded]), 0.0)
            for (nm, _, y, r), qi in zip(excluded, q.tolist(), strict=True):
                diag[nm] = (y, qi + r)
        return tuple(row[0] for row in rows), diag

    def _vertical_observed(self, inp: StepInputs) -> bool:
        """The a_z model alone separates w from the vertical wind: fused without a skew
        schedule. Under the schedule (paper V.D, Eq. 38: a_z carries airspeed
        information once the wing lifts) the zero-vertical-wind prior hands over to it
        smoothly: its variance is r_vertical_wind x 100 / K_az, the inverse of the a_z
        de-weighting, so it is itself in hover and negligible in forward flight
        (a prior switched off at 70 deg of skew would leave the vertical channel
        overconfident just as a biased a_z model takes it over)."""
        m = self.model
        if m is None or not m.axes[2]:
            return False
        if not (self.profile.filter.az_skew_schedule and self.has_skew_input):
            return True
        skew = inp.skew_rad if inp.skew_rad is not None else self.fixed_skew
        self._vw[2][0] = self._r_vw * AZ_GAIN_HOVER / az_skew_gain(skew)
        return False

    def _model_rows(self, inp, rpm_p, rpm_h, skew, accel, vel_body, rows) -> None:
        """Eq. 30-32: a_m = F(u, v, w, inputs) / m per fused body axis, H = [dF/dv / m, 0];
        with a model-bias state b_i on the axis (``bias_axes``)
        a_m = F_i / m + g(Lambda) b_i and H has g at b_i (:func:`model_bias_gain`)."""
        m = self.model
        if _model_inputs_missing(m, inp, self.has_skew_input):
            self._count_missing_inputs(inp)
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
        axes = m.axes
        x = self.ekf.x
        for i, nm in enumerate(_MODEL_AXES):
            if not axes[i]:
                continue
            j = jac[i]
            h_row = [j[0], j[1], j[2], 0.0, 0.0, 0.0, *self._extra_zeros]
            y = accel[i] - pred[i]
            if self.bias_axes:
                bi = self.ekf.bias_state(i)
                if bi >= 0:  # a_i = F_i / m + g b_i, dh/db_i = g
                    g = model_bias_gain(skew)
                    h_row[bi] = g
                    y -= g * float(x[bi])
            rows.append((nm, h_row, y, r[i] * (gain_z if i == 2 else 1.0)))

    def _count_missing_inputs(self, inp: StepInputs) -> None:
        m = self.model
        c = self.counters.model_inputs_missing
        for nm, missing in (
            ("hover_rpm", m.hover is not None and inp.hover_rpm is None),
            ("pusher_rpm", m.propeller is not None and inp.pusher_rpm is None),
            ("skew", m.wing is not None and self.has_skew_input and inp.skew_rad is None),
        ):
            if missing:
                c[nm] = c.get(nm, 0) + 1

    def _result(self, inp: StepInputs, diag, used, converging, out=None,
                flow: tuple[float, float] | None = None) -> StepResult:
        """``out``: ``AirDataEkf.outputs()`` of this step (computed if not given);
        ``flow``: alpha and beta [deg] if already computed (by the kernel)."""
        va, sig, _, u, v, w, mu_n, mu_e, mu_d, p33, p44, p55 = (
            out if out is not None else self.ekf.outputs())
        if flow is not None:
            alpha, beta = flow
        else:
            alpha = math.degrees(math.atan2(w, u)) if (u * u + w * w) > 0.25 else 0.0
            beta = (math.degrees(math.asin(max(-1.0, min(1.0, v / va)))) if va > 0.5
                    else 0.0)
        res = StepResult(
            inp.t_s, inp.rx_s, inp.dt_s, va, sig,
            inp.pitot.tas_mps if inp.pitot is not None else None,
            (mu_n, mu_e, mu_d), (p33, p44, p55), (u, v, w), alpha, beta,
            converging, not converging, diag, used, inp,
        )
        if self.bias_axes:
            res.model_bias_mps2 = self.ekf.model_bias()
        if self.gust_axes:
            res.gust_ned_mps = self.ekf.gust()
        self._last_result = res
        return res
