"""Typed input samples in SI units, body FRD and NED frames.

Every sample carries two times:

* ``t_s`` -- when the autopilot measured it, on the log's epoch time base (the
  autopilot's boot clock shifted by a fixed offset, see ``mavlink.decode``). All
  dynamics (dt, staleness, persistence times) use this clock, so a tlog processed
  offline and the same bytes replayed into the daemon give the same numbers.
* ``rx_s`` -- when it was received: the tlog record timestamp offline, the arrival
  time in the daemon. Output rows are stamped with it (``process`` contract).
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields

Vec3 = tuple[float, float, float]


def _fast_init(cls: type) -> type:
    """Give a frozen, slotted dataclass an ``__init__`` that stores each field through
    its slot descriptor instead of ``object.__setattr__``: the same stores (the class
    stays frozen against assignment after construction) at about 60 % of the cost.
    Every filter step builds some ten samples, so this is on the offline hot path."""
    fs = fields(cls)
    params = ", ".join(f.name if f.default is MISSING else f"{f.name}=_d_{f.name}"
                       for f in fs)
    body = "".join(f"    _set_{f.name}(self, {f.name})\n" for f in fs)
    ns: dict[str, object] = {f"_set_{f.name}": cls.__dict__[f.name].__set__ for f in fs}
    ns.update({f"_d_{f.name}": f.default for f in fs if f.default is not MISSING})
    exec(f"def __init__(self, {params}):\n{body}", ns)  # noqa: S102 (from field names)
    init = ns["__init__"]
    original = cls.__init__
    init.__qualname__ = original.__qualname__
    init.__annotations__ = original.__annotations__
    init.__doc__ = original.__doc__
    cls.__init__ = init
    return cls


@_fast_init
@dataclass(frozen=True, slots=True)
class ImuSample:
    """Specific force [m/s^2] and angular rate [rad/s], body FRD.

    A level vehicle at rest reads accel_frd_mps2 ~ (0, 0, -9.81).
    """

    t_s: float
    rx_s: float
    accel_frd_mps2: Vec3
    gyro_frd_radps: Vec3
    source: str = ""


@_fast_init
@dataclass(frozen=True, slots=True)
class AttitudeSample:
    """Euler angles ZYX (roll, pitch, yaw) [rad] of body FRD relative to NED."""

    t_s: float
    rx_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    source: str = ""


@_fast_init
@dataclass(frozen=True, slots=True)
class VelocitySample:
    """Ground velocity in NED [m/s] (GNSS or the autopilot's navigation filter)."""

    t_s: float
    rx_s: float
    vel_ned_mps: Vec3
    source: str = ""
    #: 1-sigma speed accuracy reported by the receiver [m/s], when it reports one.
    accuracy_mps: float | None = None


@_fast_init
@dataclass(frozen=True, slots=True)
class PitotSample:
    """The pitot reading as true airspeed [m/s] (and the EAS it came from)."""

    t_s: float
    rx_s: float
    tas_mps: float
    eas_mps: float
    source: str = ""


@_fast_init
@dataclass(frozen=True, slots=True)
class RpmSample:
    """Motor speed [RPM] of one logical motor group: ``"pusher"`` or ``"hover"``; or
    what the autopilot commands an input to (``"pusher_cmd"``, ``"hover_cmd"`` [RPM],
    ``"skew_cmd"`` [rad]; InputsSection.*_command)."""

    t_s: float
    rx_s: float
    group: str
    rpm: float
    source: str = ""


@_fast_init
@dataclass(frozen=True, slots=True)
class SkewSample:
    """Wing skew angle [rad]: 0 wing over the fuselage (hover), pi/2 fully extended."""

    t_s: float
    rx_s: float
    skew_rad: float
    source: str = ""


@_fast_init
@dataclass(frozen=True, slots=True)
class AirSample:
    """Static air state: pressure [Pa], temperature [K] (either may be None)."""

    t_s: float
    rx_s: float
    static_pressure_pa: float | None
    temperature_k: float | None
    source: str = ""


@_fast_init
@dataclass(frozen=True, slots=True)
class AltitudeSample:
    """Altitude above mean sea level and above home [m]."""

    t_s: float
    rx_s: float
    alt_amsl_m: float | None
    rel_alt_m: float | None
    source: str = ""


@_fast_init
@dataclass(frozen=True, slots=True)
class LandedSample:
    """The autopilot's own landed state: True on ground, False in air;
    ``taking_off_or_landing`` while it reports MAV_LANDED_STATE_TAKEOFF or _LANDING."""

    t_s: float
    rx_s: float
    on_ground: bool
    source: str = ""
    taking_off_or_landing: bool = False


@_fast_init
@dataclass(frozen=True, slots=True)
class ReferenceWindSample:
    """The autopilot's own wind estimate, NED [m/s] ("blowing towards"), for comparison."""

    t_s: float
    rx_s: float
    wind_ned_mps: Vec3
    source: str = ""


Sample = (
    ImuSample
    | AttitudeSample
    | VelocitySample
    | PitotSample
    | RpmSample
    | SkewSample
    | AirSample
    | AltitudeSample
    | LandedSample
    | ReferenceWindSample
)
