"""Vehicle profile: input mapping, force-model coefficients and filter tuning.

A profile is a TOML file (``config/vsqp.toml``, ``config/quadplane.toml``,
``config/fixedwing.toml``, ``config/kinematic.toml``); unknown keys are rejected so a
typo fails at start with its dotted path.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from synthair_companion.settings.limits import MAX_FILTER_HZ, MAX_PREFILTER_HZ

Positive = Annotated[float, Field(gt=0)]
Var3 = Annotated[list[Annotated[float, Field(gt=0)]], Field(min_length=3, max_length=3)]
NonNegative3 = Annotated[list[Annotated[float, Field(ge=0)]], Field(min_length=3, max_length=3)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ChannelSource(_Strict):
    """Where a scalar input (RPM, skew) comes from.

    ``message`` kinds:
      * ``ESC_TELEMETRY``: ``indices`` are 0-based ESC numbers across ESC_TELEMETRY_1_TO_4,
        5_TO_8 and 9_TO_12; the mean RPM of the listed ESCs is used.
      * ``RPM``: ArduPilot RPM message, ``indices`` 0 -> rpm1, 1 -> rpm2.
      * ``RAW_RPM``: ``indices`` are RAW_RPM.index values.
      * ``SERVO_OUTPUT_RAW``: ``indices`` are 1-based servo channels; the mean PWM [us]
        is mapped linearly from [raw_min, raw_max] to [value_min, value_max].
      * ``THROTTLE``: VFR_HUD.throttle [%] mapped linearly like a servo.
      * ``NAMED_VALUE_FLOAT``: the float called ``name``, times ``scale``.
      * ``FIXED``: the constant ``value`` (e.g. a fixed wing's skew of 90 deg).
    Skew values are in degrees (converted to rad at decode time).
    """

    message: Literal[
        "ESC_TELEMETRY", "RPM", "RAW_RPM", "SERVO_OUTPUT_RAW", "THROTTLE", "NAMED_VALUE_FLOAT",
        "FIXED",
    ]
    indices: list[int] = Field(default_factory=lambda: [0])
    name: str | None = None
    raw_min: float = 1000.0
    raw_max: float = 2000.0
    value_min: float = 0.0
    value_max: float = 1.0
    scale: float = 1.0
    value: float = 0.0

    @model_validator(mode="after")
    def _check(self) -> ChannelSource:
        if self.message == "NAMED_VALUE_FLOAT" and not self.name:
            raise ValueError("NAMED_VALUE_FLOAT needs 'name'")
        if self.message in ("SERVO_OUTPUT_RAW", "THROTTLE") and self.raw_max <= self.raw_min:
            raise ValueError("raw_max must be greater than raw_min")
        if not self.indices and self.message not in ("NAMED_VALUE_FLOAT", "FIXED", "THROTTLE"):
            raise ValueError("indices must not be empty")
        return self


IMU_MESSAGES = ("HIGHRES_IMU", "SCALED_IMU", "RAW_IMU", "SCALED_IMU2", "SCALED_IMU3")
ATTITUDE_MESSAGES = ("ATTITUDE", "ATTITUDE_QUATERNION")
VELOCITY_MESSAGES = ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "GPS_RAW_INT")
PITOT_MESSAGES = ("SCALED_PRESSURE", "SCALED_PRESSURE2", "AIRSPEED", "HIGHRES_IMU", "VFR_HUD")


class InputsSection(_Strict):
    """Which MAVLink message feeds which input, in priority order. A lower-priority
    source is used only while no higher-priority one has been seen for
    ``failover_s`` (so a log with both RAW_IMU and HIGHRES_IMU uses HIGHRES_IMU)."""

    imu: list[Literal[IMU_MESSAGES]] = Field(default_factory=lambda: list(IMU_MESSAGES))
    attitude: list[Literal[ATTITUDE_MESSAGES]] = Field(
        default_factory=lambda: list(ATTITUDE_MESSAGES)
    )
    velocity: list[Literal[VELOCITY_MESSAGES]] = Field(
        default_factory=lambda: list(VELOCITY_MESSAGES)
    )
    #: VFR_HUD last: on ArduPlane it is the autopilot's own estimate when the sensor is
    #: not in use (integration_notes.md), so it is only a last resort.
    pitot: list[Literal[PITOT_MESSAGES]] = Field(
        default_factory=lambda: ["SCALED_PRESSURE", "AIRSPEED", "VFR_HUD"]
    )
    failover_s: Positive = 1.0
    #: AIRSPEED.id of the pitot. The autopilot's other instances are not it: with the
    #: Lua script, ArduPilot's ARSPD2 (id 1) is our own synthetic airspeed fed back.
    pitot_airspeed_id: Annotated[int, Field(ge=0, le=255)] = 0
    #: ArduPilot ARSPD_RATIO default (AP_Airspeed: 1.9936); replaced by
    #: AIRSPEED_AUTOCAL.ratio or a PARAM_VALUE ARSPD_RATIO seen in the stream.
    pitot_ratio: Positive = 1.9936
    #: AIRSPEED.airspeed and VFR_HUD.airspeed are equivalent airspeed on ArduPilot.
    reported_airspeed_is_eas: bool = True
    #: Each of these is one source or a list of sources in priority order (the same
    #: failover rule as above), e.g. ESC telemetry first, the servo PWM as a fallback.
    pusher_rpm: list[ChannelSource] | None = None
    hover_rpm: list[ChannelSource] | None = None
    skew_deg: list[ChannelSource] | None = None
    #: What the autopilot commands each of those inputs to (its servo or throttle
    #: output), mapped onto the input's units (RPM, deg) by the source's linear map.
    #: When an input's sensor fails, the monitor substitutes a fit of the sensor on its
    #: command, learnt in healthy flight (monitors/substitute.py), for the excluded
    #: reading. None: a failed input's model rows are excluded instead.
    pusher_command: list[ChannelSource] | None = None
    hover_command: list[ChannelSource] | None = None
    skew_command: list[ChannelSource] | None = None

    @field_validator("pusher_rpm", "hover_rpm", "skew_deg", "pusher_command", "hover_command",
                     "skew_command", mode="before")
    @classmethod
    def _one_or_many(cls, v):
        if isinstance(v, dict | ChannelSource):
            return [v]
        if isinstance(v, list) and not v:
            raise ValueError("give at least one source")
        return v


class FuselageSection(_Strict):
    kx: float
    ky_beta: float = 0.0
    ky_v: float = 0.0


class HoverSection(_Strict):
    kx: float
    ky: float
    kz: float
    min_rpm: float = 2500.0


class PropellerSection(_Strict):
    k1: float
    k2: float
    k3: float
    min_rpm: float = 500.0


class WingSection(_Strict):
    kx: Annotated[list[float], Field(min_length=4, max_length=4)]
    kz: Annotated[list[float], Field(min_length=4, max_length=4)]
    ky: float = 0.0


class ModelSection(_Strict):
    fuselage: FuselageSection | None = None
    hover: HoverSection | None = None
    propeller: PropellerSection | None = None
    wing: WingSection | None = None
    alpha_limit_deg: Annotated[float, Field(gt=0, le=45)] = 15.0
    #: Which accelerometer axes are fused as model measurements (Eq. 30-32).
    fuse_axes: Annotated[list[bool], Field(min_length=3, max_length=3)] = Field(
        default_factory=lambda: [True, True, True]
    )


class NoiseSection(_Strict):
    """Covariances. Defaults are the paper's Table 2 (VSQP, variances at rest)."""

    #: Accelerometer variance per axis [(m/s^2)^2], applied per step at ``reference_rate_hz``.
    q_accel: Var3 = Field(default_factory=lambda: [1.2e-4, 6.2e-4, 3.0e-4])
    #: Gyro variance per axis [(rad/s)^2], same convention.
    q_gyro: Var3 = Field(default_factory=lambda: [3.1e-9, 1.2e-9, 1.3e-9])
    #: Wind random-walk density [(m/s)^2/s]: multiplied by dt (vsqp_model.md).
    q_wind: Var3 = Field(default_factory=lambda: [1.25e-4, 1.25e-4, 1.25e-5])
    #: GNSS velocity variance per measurement [(m/s)^2].
    r_gnss: Var3 = Field(default_factory=lambda: [4.1e-5, 4.2e-5, 1.4e-4])
    #: Model specific-force variance [(m/s^2)^2] (sensor plus model error).
    r_accel_model: Var3 = Field(default_factory=lambda: [5e-5, 1e-4, 5e-4])
    #: Zero-sideslip pseudo-measurement v = 0 [(m/s)^2]; None disables it. PX4's wind
    #: estimator fuses beta = 0 the same way; without a lateral model, sideslip is
    #: otherwise unobservable.
    r_sideslip: Annotated[float, Field(gt=0)] | None = None
    #: Zero-vertical-wind pseudo-measurement mu_d = 0 [(m/s)^2], fused where nothing
    #: else separates w from mu_d (no a_z model, or one de-weighted by the skew
    #: schedule: hover, paper V.D); None disables it. PX4's wind estimator and
    #: ArduPilot's EKF3 carry horizontal wind only (vertical wind taken as zero).
    #: GNSS only sees w + mu_d, and a model error walks the pair apart (a 7 m/s w
    #: against a -7 m/s mu_d in a simulated VSQP hover); 1 (m/s)^2 is the size of
    #: low-altitude vertical turbulence (Dryden sigma_w about 1 m/s, moderate).
    r_vertical_wind: Annotated[float, Field(gt=0)] | None = 1.0
    #: Model-bias random-walk density per body axis x, y, z [(m/s^2)^2/s], or None. A
    #: nonzero entry on a fused model axis adds a state b_i, the force model's
    #: specific-force error on that axis (a_i = F_i / m + sin^2(skew) b_i, core/ekf.py):
    #: a model whose coefficients are off by some percent is biased, and the bias,
    #: pinned down by the kinematics (GNSS over turns), is then learnt instead of turned
    #: into an airspeed error. It needs calm or lightly turbulent air: gusts look like
    #: a bias to it (core/ekf.py has the numbers). Only for the force-model estimator;
    #: None (the default, every shipped profile) keeps the 6-state filter.
    q_model_bias: NonNegative3 | None = None
    #: Horizontal gust standard deviation sigma_g [m/s], or None. Set, the force-model
    #: estimator's wind is a slow mean (q_wind) plus north and east gust states, each a
    #: first-order Gauss-Markov process of stationary standard deviation sigma_g and
    #: correlation time gust_length_m / airspeed (Dryden, Wenz & Johansen Eq. 11-15;
    #: core/ekf.py). Moderate low-altitude turbulence is about 2.2 m/s at 50 m
    #: (MIL-F-8785C, W20 = 14 m/s); None (the default) keeps the wind a random walk.
    gust_sigma_mps: Annotated[float, Field(gt=0)] | None = None
    #: Gust length scale L_g [m] (Dryden L_u = L_v: about 200 m at 50 m height).
    gust_length_m: Positive = 200.0
    #: The least speed [m/s] in the gust correlation time L_g / V (a hovering vehicle
    #: still sees gusts change; the simulator floors V the same way).
    gust_min_speed_mps: Positive = 1.0
    #: The rate at which the per-step variances above were identified. The paper ran
    #: at 25 Hz; at another rate the process variances scale with dt / (1/25 s).
    reference_rate_hz: Annotated[float, Field(gt=0, le=MAX_FILTER_HZ)] = 25.0


class FilterSection(_Strict):
    rate_hz: Annotated[float, Field(gt=0, le=MAX_FILTER_HZ)] = 25.0
    #: 2nd-order Butterworth prefilter cutoff (paper Section V: 5 Hz). Capped at
    #: 0.4 x the step rate, where the inputs are slower than the filter wants.
    prefilter_hz: Annotated[float, Field(gt=0, le=MAX_PREFILTER_HZ)] | None = 5.0
    #: An input older than this [s] is stale: held values are no longer used.
    staleness_s: Positive = 0.6
    #: A gap between IMU samples longer than this [s] restarts the step clock.
    max_gap_s: Positive = 1.0
    #: A gap longer than this [s] re-initialises the filter.
    reinit_gap_s: Positive = 5.0
    quick_convergence_s: Annotated[float, Field(ge=0)] = 20.0
    #: Wind Q multiplier while converging (paper Section V.D: x100; the C++ port's
    #: x0.01 was a defect).
    quick_convergence_gain: Annotated[float, Field(ge=1)] = 100.0
    #: Eq. 38 a_z covariance schedule by skew; only meaningful with a skew input.
    az_skew_schedule: bool = True
    #: Floor the accelerometer process noise by its measured high-frequency variance
    #: (vibration in hover, turbulence); the paper measured Table 2 at rest.
    adaptive_accel_noise: bool = True
    #: GNSS outlier gate: a fix whose innovation norm exceeds
    #: max(gnss_gate_min_mps, gnss_gate_sigma * sqrt(trace S)) is not fused (ArduPilot
    #: and PX4 gate velocity innovations at 5 sigma). It is still reported, so the GNSS
    #: monitor sees it.
    gnss_gate_sigma: Annotated[float, Field(gt=0)] = 5.0
    gnss_gate_min_mps: Annotated[float, Field(gt=0)] = 3.0
    #: Without a force model the along-track wind is unobservable until the vehicle
    #: turns (Borup et al. V: persistence of excitation). The kinematic estimate is
    #: marked not valid (and the pitot not judged against it) until the ground course
    #: has swept this much since the filter started [deg] (core/excitation.py: the
    #: course, not the heading, which gusts and hover yaw turn too).
    kinematic_min_course_change_deg: Annotated[float, Field(ge=0)] = 90.0
    #: The zero-sideslip pseudo-measurement holds only wing-borne: it is fused while
    #: the estimate's airspeed is at least this [m/s]. In hover or slow transition the
    #: nose need not point into the wind, and fusing it there teaches the filter a wrong
    #: wind with false confidence (a SITL quadplane hover: 6 m/s wrong, variance 0.002).
    #: 0: always fused (a fixed-wing in the air is always wing-borne).
    sideslip_min_airspeed_mps: Annotated[float, Field(ge=0)] = 0.0
    #: Initial body-velocity variance [(m/s)^2] (paper: identity).
    p0_velocity: Positive = 1.0
    #: Initial wind variance [(m/s)^2]. The paper sets it to the wind Q, which claims
    #: the wind is known to a few cm/s at takeoff; 25 says "about 5 m/s", so the
    #: estimate reports itself unconverged until turns or the model pin the wind down.
    #: None: the paper's value.
    p0_wind: Positive | None = 25.0
    #: Initial variance of each model-bias state [(m/s^2)^2] (NoiseSection.q_model_bias):
    #: the specific-force error a model good to +-15 % has, about 0.5 m/s^2 (1 sigma).
    p0_model_bias: Positive = 0.25
    #: Initial body velocity from the first GNSS velocity assuming zero wind (True), or
    #: zero as in the paper (False).
    init_from_gnss: bool = True


class TakeoffSection(_Strict):
    """When the filter starts (paper V.C: only once airborne). The autopilot's landed
    state wins where it reports one; otherwise ground speed or height above home."""

    use_landed_state: bool = True
    min_ground_speed_mps: Positive = 4.0
    min_rel_alt_m: Positive = 3.0
    #: Seconds the condition must hold.
    hold_s: Annotated[float, Field(ge=0)] = 0.5


class VehicleSection(_Strict):
    name: str
    kind: Literal["vsqp", "quadplane", "fixedwing", "generic"] = "generic"
    mass_kg: Positive


class Profile(_Strict):
    vehicle: VehicleSection
    inputs: InputsSection = Field(default_factory=InputsSection)
    model: ModelSection | None = None
    noise: NoiseSection = Field(default_factory=NoiseSection)
    filter: FilterSection = Field(default_factory=FilterSection)
    takeoff: TakeoffSection = Field(default_factory=TakeoffSection)
    #: Estimator used when none is named: "force-model" if a model exists.
    default_estimator: Literal["kinematic", "force-model"] | None = None

    @field_validator("model")
    @classmethod
    def _model_has_component(cls, m: ModelSection | None) -> ModelSection | None:
        if m is not None and not any((m.fuselage, m.hover, m.propeller, m.wing)):
            raise ValueError("model needs at least one component (fuselage, hover, ...)")
        return m

    def estimator_name(self, requested: str | None) -> str:
        name = requested or self.default_estimator or (
            "force-model" if self.model else "kinematic"
        )
        if name not in ESTIMATORS:
            raise ValueError(f"estimator: unknown {name!r} (choose from {', '.join(ESTIMATORS)})")
        if name == "force-model" and self.model is None:
            raise ValueError(
                f"estimator: 'force-model' needs a [model] section; profile "
                f"{self.vehicle.name!r} has none"
            )
        return name

    @property
    def has_skew_input(self) -> bool:
        src = self.inputs.skew_deg or []
        return any(s.message != "FIXED" for s in src)

    def fixed_skew_rad(self) -> float:
        for s in self.inputs.skew_deg or []:
            if s.message == "FIXED":
                return math.radians(s.value)
        return math.pi / 2


ESTIMATORS = ("kinematic", "force-model")

#: Where profiles are looked up by name: the deployment's configuration directory first
#: (a site's own or edited profiles), then the ones shipped in the package
#: (``synthair_companion/profiles``, the checkout's ``config/`` in the wheel).
PROFILE_DIRS = (
    Path("/etc/synthair-companion"),
    Path(__file__).resolve().parent.parent / "profiles",
)


def _find_profile(name: str) -> Path | None:
    for d in PROFILE_DIRS:
        p = d / f"{name}.toml"
        if p.exists():
            return p
    return None


def shipped_profiles() -> list[str]:
    """Profile files by name (a profile has a [vehicle] table; service configs do not)."""
    names = {p.stem for d in PROFILE_DIRS if d.is_dir() for p in d.glob("*.toml")
             if "[vehicle]" in p.read_text(errors="replace")}
    return sorted(names)


def load_profile(name_or_path: str | Path) -> Profile:
    """Load a profile by shipped name (``vsqp``) or TOML path. Raises ValueError with
    the file and the dotted field path on invalid content."""
    p = Path(name_or_path)
    if not p.suffix and not p.is_file():  # a directory ./vsqp does not hide the profile
        p = _find_profile(str(name_or_path)) or p
    if not p.is_file():
        shipped = ", ".join(shipped_profiles())
        raise ValueError(f"profile {name_or_path!r} not found (shipped: {shipped})")
    return profile_from_dict(read_toml(p), source=str(p))


def read_toml(path: Path) -> dict:
    """The tables of a TOML file; ValueError naming the file and the reason (missing,
    unreadable, not UTF-8 text, not TOML)."""
    try:
        with Path(path).open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ValueError(f"{path}: no such file") from exc
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: invalid TOML: not UTF-8 text (byte {exc.start})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: invalid TOML: {exc}") from exc


def profile_from_dict(data: dict, source: str = "<dict>") -> Profile:
    from pydantic import ValidationError

    try:
        return Profile.model_validate(data)
    except ValidationError as exc:
        raise ValueError(f"{source}: {format_validation_error(exc)}") from exc


def format_validation_error(exc) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in err["loc"])
        parts.append(f"{loc}: {err['msg']}")
    return "; ".join(parts)
