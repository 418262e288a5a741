"""The one pipeline: samples in, estimates out (plausibility -> synchroniser -> EKF).

Used unchanged by ``synthair process``, the daemon and the simulator tests. It never
reads the clock: time comes from the samples only. It composes: the plausibility check
(``plausibility``), the synchroniser and takeoff detector (:class:`SampleFront`), the
filter (``ekf.AirDataEkf``, which owns its measurement rows) and the results
(:class:`StepResult`). Monitors hook in through ``StepResult`` (innovations) and
``exclude`` (measurements to leave out).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from synthair_companion.core import samples as S
from synthair_companion.core.ekf import MEAS_NAMES, AirDataEkf, Noise, StepOptions
from synthair_companion.core.excitation import CourseSpan
from synthair_companion.core.frames import Mat3, dcm_rows
from synthair_companion.core.plausibility import plausible
from synthair_companion.core.synchroniser import StepInputs, Synchroniser
from synthair_companion.core.takeoff import TakeoffDetector
from synthair_companion.models import build_force_model
from synthair_companion.settings.profile import Profile

__all__ = ["MEAS_NAMES", "Pipeline", "PipelineCounters", "SampleFront", "StepResult",
           "exclusion_bits", "plausible"]

#: Zero-sideslip pseudo-measurement variance used by the kinematic estimator when the
#: profile sets none [(m/s)^2]: 1 m/s at 20 m/s is about 3 deg of sideslip.
DEFAULT_R_SIDESLIP = 1.0
#: The vertical wind's initial variance relative to the horizontal one: vertical wind
#: is close to zero (the paper gives it a Q ten times smaller), so (0.5 m/s)^2 for 25.
VERTICAL_WIND_P0_FRACTION = 0.01


def substituted_inputs(sub: dict[int, tuple[float, float]],
                       commands: tuple[float | None, ...] | None, rpm_p: float,
                       rpm_h: float, skew: float) -> tuple[float, float, float, bool]:
    """The model inputs with each substituted one taken from its command (a + b x; an
    RPM is 0 for a command at or below 0, the motor off, and never negative), and
    whether a substituted input's command is missing."""
    vals = [rpm_p, rpm_h, skew]
    missing = False
    for i, (a, b) in sub.items():
        x = commands[i] if commands is not None else None
        if x is None:
            missing = True
        elif i == 2:
            vals[i] = a + b * x
        else:
            vals[i] = max(a + b * x, 0.0) if x > 0.0 else 0.0
    return vals[0], vals[1], vals[2], missing


def _model_inputs_missing(m, inp: StepInputs, has_skew_input: bool) -> bool:
    """A model component's input has no fresh value this step (no model rows then)."""
    return ((m.hover is not None and inp.hover_rpm is None)
            or (m.propeller is not None and inp.pusher_rpm is None)
            or (m.wing is not None and has_skew_input and inp.skew_rad is None))


def exclusion_bits(exclude: set[str]) -> int:
    """The filter step's exclusion mask: bit k for MEAS_NAMES[k] (``"gnss"``: all 3)."""
    gnss = "gnss" in exclude
    return sum(1 << k for k, nm in enumerate(MEAS_NAMES)
               if nm in exclude or (gnss and nm.startswith("gnss")))


def _ignore(_s) -> None:
    """Samples the pipeline does not use (static air state, the reference wind)."""


class SampleFront:
    """The sample side of the pipeline: routes each plausible sample to the
    synchroniser or the takeoff detector and returns the inputs of a filter step when
    an IMU sample completes one.

    It reads nothing of the filter or the monitors, so what it returns is a function
    of the sample stream alone: the offline edge may run it in another process than
    the filter (``offline/parallel.py``) and get the same steps.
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
        """One plausible sample (see ``plausibility.plausible``); one dispatch on its exact type."""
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
        r_ss = n.r_sideslip
        if self.estimator == "kinematic" and r_ss is None:
            r_ss = DEFAULT_R_SIDESLIP
        if self.model is not None and self.model.axes[1]:
            r_ss = None  # the lateral model replaces the pseudo-measurement
        self.r_sideslip = r_ss
        self.fixed_skew = profile.fixed_skew_rad()
        self.has_skew_input = profile.has_skew_input
        options = StepOptions(
            r_sideslip=r_ss, sideslip_min_airspeed_mps=f.sideslip_min_airspeed_mps,
            gnss_gate_min_mps=f.gnss_gate_min_mps, gnss_gate_sigma=f.gnss_gate_sigma,
            staleness_s=f.staleness_s, prefilter_hz=f.prefilter_hz,
            adaptive_accel_noise=f.adaptive_accel_noise, r_vertical_wind=n.r_vertical_wind,
            az_schedule=bool(f.az_skew_schedule and self.has_skew_input))
        self.ekf = AirDataEkf(self.noise, self.bias_axes, self.gust_axes, model=self.model,
                              options=options)
        self.counters = PipelineCounters()
        #: Measurement names a monitor has excluded (see MEAS_NAMES; "gnss" = all 3).
        self.exclude: set[str] = set()
        #: Added to the specific force before the filter [m/s^2, FRD]: a monitor's
        #: estimate of a failed accelerometer axis' error (monitors/imu_gnss.py).
        self.accel_correction_mps2 = [0.0, 0.0, 0.0]
        #: A monitor's stand-in for a failed model input: input index (0 pusher RPM,
        #: 1 hover RPM, 2 skew) -> (a, b), the input taken as a + b x from its command x
        #: (StepInputs.commands; monitors/substitute.py). Without a fresh command the
        #: step runs without the model.
        self.substitute: dict[int, tuple[float, float]] = {}
        self._started_t: float | None = None
        self._last_step_t: float | None = None
        self._course = CourseSpan()
        self._last_result: StepResult | None = None
        self._rotation: tuple[StepInputs | None, Mat3 | None] = (None, None)

    # ------------------------------------------------------------------ entry point
    @property
    def sync(self) -> Synchroniser:
        return self.front.sync

    @property
    def takeoff(self) -> TakeoffDetector:
        return self.front.takeoff

    def feed(self, s: S.Sample) -> StepResult | None:
        if not plausible(s):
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
    def started_t_s(self) -> float | None:
        """When the filter (re)started [s], or None while it is not running."""
        return self._started_t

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

    def _step(self, inp: StepInputs, in_air: bool,
              last_velocity: S.VelocitySample | None) -> StepResult | None:
        if not in_air:
            self._started_t = None
            return None
        if inp.attitude is None:
            self.counters.steps_without_attitude += 1
            return None
        f = self.profile.filter
        t = inp.t_s
        r_eb = dcm_rows(*inp.attitude)
        self._rotation = (inp, r_eb)
        starting = (self._started_t is None
                    or (self._last_step_t is not None and t - self._last_step_t > f.reinit_gap_s))
        if starting:
            self._start(inp, np.array(r_eb), last_velocity)
        self._last_step_t = t
        # Excitation (Borup et al. Section V: the kinematic wind estimate converges only
        # under persistence of excitation): how far the ground course has swept since
        # the filter started (core/excitation.py).
        vel = inp.velocity
        if vel is not None:
            self._course.update(vel.vel_ned_mps[0], vel.vel_ned_mps[1])
        rpm_p = inp.pusher_rpm if inp.pusher_rpm is not None else 0.0
        rpm_h = inp.hover_rpm if inp.hover_rpm is not None else 0.0
        skew = inp.skew_rad if inp.skew_rad is not None else self.fixed_skew
        commanded_missing = False
        if self.substitute:
            rpm_p, rpm_h, skew, commanded_missing = substituted_inputs(
                self.substitute, inp.commands, rpm_p, rpm_h, skew)
        a, c = inp.accel, self.accel_correction_mps2
        raw = (a[0] + c[0], a[1] + c[1], a[2] + c[2], *inp.gyro, float(rpm_p), float(rpm_h),
               float(skew))
        converging = t - self._started_t < f.quick_convergence_s
        do_model = self.model is not None
        if do_model and _model_inputs_missing(self.model, inp, self.has_skew_input):
            self._count_missing_inputs(inp)
            do_model = False
        if commanded_missing:
            self.counters.model_inputs_missing["command"] = (
                self.counters.model_inputs_missing.get("command", 0) + 1)
            do_model = False
        fix = None
        if vel is not None:
            fix = (*vel.vel_ned_mps, vel.accuracy_mps, inp.t_s - vel.t_s)
        out = self.ekf.step(
            inp.dt_s, f.quick_convergence_gain if converging else 1.0, raw, r_eb, fix,
            do_model=do_model, exclude_bits=exclusion_bits(self.exclude) if self.exclude else 0,
            prior_allowed=not starting)
        if out is None or not out.outputs[2]:
            # Never let NaN out (nor a singular update's state): restart from the
            # measurements at the next step.
            self.counters.nonfinite_reset += 1
            self._started_t = None
            return None
        if out.gnss_gated:
            self.counters.gnss_gated += 1
        res = self._result(inp, out, converging)
        res.course_change_deg = self._course.span_deg
        if self.model is None and res.course_change_deg < f.kinematic_min_course_change_deg:
            res.excited = False
            res.valid = False
        return res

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

    def _result(self, inp: StepInputs, out, converging: bool) -> StepResult:
        va, sig, _, u, v, w, mu_n, mu_e, mu_d, p33, p44, p55 = out.outputs
        res = StepResult(
            inp.t_s, inp.rx_s, inp.dt_s, va, sig,
            inp.pitot.tas_mps if inp.pitot is not None else None,
            (mu_n, mu_e, mu_d), (p33, p44, p55), (u, v, w), out.alpha_deg, out.beta_deg,
            converging, not converging, out.diag, out.fused, inp,
        )
        res.gnss_gated = out.gnss_gated
        if self.bias_axes:
            res.model_bias_mps2 = self.ekf.model_bias()
        if self.gust_axes:
            res.gust_ned_mps = self.ekf.gust()
        self._last_result = res
        return res
