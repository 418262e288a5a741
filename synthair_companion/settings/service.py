"""Service configuration: what a deployment sets in one TOML file.

The vehicle profile is referenced by name or path (``profile = "vsqp"``); monitors'
thresholds live in ``[monitors]`` (defaults in monitors/config.py). A file that has a
``[vehicle]`` table is a vehicle profile, and is accepted wherever a service config
is (``--config``), with default monitors.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from synthair_companion.mavlink import session
from synthair_companion.monitors.config import MonitorsSection
from synthair_companion.settings.limits import (
    MAX_BAUD,
    MAX_HEARTBEAT_HZ,
    MAX_OUTPUT_HZ,
    MAX_STREAM_HZ,
)
from synthair_companion.settings.profile import (
    ESTIMATORS,
    Profile,
    format_validation_error,
    load_profile,
    profile_from_dict,
    read_toml,
)
from synthair_companion.settings.zenoh import ZenohSection

_Pos = Annotated[float, Field(gt=0)]
_NonNeg = Annotated[float, Field(ge=0)]
#: the rates' upper bounds, each justified in settings/limits.py
_OutputHz = Annotated[float, Field(ge=0, le=MAX_OUTPUT_HZ)]

#: Default stream requests [Hz]: what ArduPilot sends and the estimator reads (IMU and
#: attitude at the filter rate, velocity and pitot at 10 Hz, VFR_HUD for throttle).
DEFAULT_STREAM_RATES_HZ: dict[str, float] = {
    "RAW_IMU": 25.0,
    "ATTITUDE": 25.0,
    "GLOBAL_POSITION_INT": 10.0,
    "SCALED_PRESSURE": 10.0,
    "VFR_HUD": 4.0,
}


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class MavlinkSection(_Section):
    """``[mavlink]``: the links and who we talk to."""

    #: Link URLs (``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
    #: ``tcpin:HOST:PORT``, ``serial:DEVICE:BAUD``). The first one is the autopilot's;
    #: the others are mirrors (a GCS) that also receive everything we send.
    links: list[str] = Field(default_factory=lambda: ["udpin:127.0.0.1:14550"], min_length=1)
    #: Autopilot system id to follow; None: the first system that sends an autopilot
    #: HEARTBEAT (autopilot != INVALID, type != GCS). Other systems are ignored.
    system_id: int | None = Field(default=None, ge=1, le=255)
    #: Forward raw frames both ways between the first link and every other link (we
    #: act as a router: a GCS on a mirror link sees the autopilot and us).
    mirror: bool = False
    #: MAVLink2 signing key file (32 raw bytes, 64 hex digits or base64; see
    #: mavlink/signing.py). Set: every frame we send is signed.
    signing_key_file: Path | None = None
    #: With a signing key: drop unsigned incoming frames (RADIO_STATUS excepted). A key
    #: that admits unsigned frames stops no spoofer, so this is on unless turned off
    #: (an autopilot that does not sign yet: MAVLink's "signing not enforced").
    reject_unsigned: bool = True
    #: Our link id in outgoing signatures (0-255).
    signing_link_id: int = Field(default=0, ge=0, le=255)
    #: No autopilot HEARTBEAT for this long [s, wall clock]: the autopilot is lost
    #: (reported; when it comes back the streams are requested again).
    heartbeat_timeout_s: _Pos = session.HEARTBEAT_TIMEOUT_S
    #: udpin: a peer not heard for this long [s] is no longer replied to.
    peer_timeout_s: _Pos = 10.0

    @field_validator("links")
    @classmethod
    def _urls(cls, v: list[str]) -> list[str]:
        from synthair_companion.links import LinkUrlError, parse_link_url

        for i, url in enumerate(v):
            try:
                parse_link_url(url)
            except LinkUrlError as exc:
                raise ValueError(f"link {i}: {exc}") from None
        return v


class OutputsSection(_Section):
    """``[outputs]``: what we send to the autopilot/GCS and how often."""

    #: AIRSPEED + NAMED_VALUE_FLOAT SYN_ASPD/SYN_ASIG/PITOT_RES(/PITOT_FLT) rate [Hz,
    #: on the log/step time base]; 0 disables.
    airspeed_hz: _OutputHz = 10.0
    #: WIND_COV rate [Hz, step time base]; 0 disables.
    wind_hz: _OutputHz = 2.0
    #: Our HEARTBEAT rate [Hz, wall clock: sent even while the estimator is not
    #: stepping, e.g. on the ground]; 0 disables.
    heartbeat_hz: Annotated[float, Field(ge=0, le=MAX_HEARTBEAT_HZ)] = session.HEARTBEAT_HZ
    #: Send NAMED_VALUE_FLOAT PITOT_FLT (1.0 while the pitot is failed) for the Lua
    #: airspeed script (tools/ardupilot/).
    lua_fault_flag: bool = True
    #: AIRSPEED.id of our synthetic sensor: our component id by default, clear of the
    #: autopilot's own sensor instances (ArduPilot sends AIRSPEED id 0, 1, ... for its
    #: ARSPD, ARSPD2, ...; id 0 made ours look like the autopilot's pitot).
    airspeed_sensor_id: int = Field(default=191, ge=0, le=255)
    #: Where MSPv2 MSP2_SENSOR_AIRSPEED goes (ArduPilot ARSPD_TYPE=14, INAV): a serial
    #: device (at ``msp_baud``) or a link URL, e.g. ``tcp:127.0.0.1:5772`` for an ArduPilot
    #: SITL ``--serial2 tcp:5772``; None: no MSP output. Sent at ``airspeed_hz`` while the
    #: estimate is valid.
    msp_port: str | None = None
    msp_baud: int = Field(default=115200, gt=0, le=MAX_BAUD)
    #: Pitot ratio used to turn our airspeed into the differential pressure MSP
    #: carries; None: the autopilot's (AIRSPEED_AUTOCAL / ARSPD_RATIO seen in the
    #: stream, else the profile's ``inputs.pitot_ratio``).
    msp_ratio: float | None = Field(default=None, gt=0)


class StreamsSection(_Section):
    """``[streams]``: the message rates we ask the autopilot for, and the check."""

    #: Ask for the streams (MAV_CMD_SET_MESSAGE_INTERVAL, falling back to
    #: REQUEST_DATA_STREAM when the autopilot refuses it or does not answer).
    request: bool = True
    #: Message name -> requested rate [Hz].
    rates: dict[str, Annotated[float, Field(gt=0, le=MAX_STREAM_HZ)]] = Field(
        default_factory=lambda: dict(DEFAULT_STREAM_RATES_HZ))
    #: Wait this long [s, wall] for a COMMAND_ACK before falling back.
    ack_timeout_s: _Pos = session.ACK_TIMEOUT_S
    #: A stream received below ``min_fraction`` x its requested rate ...
    min_fraction: Annotated[float, Field(gt=0, le=1)] = session.MIN_FRACTION
    #: ... over a ``window_s`` window, ``settle_s`` after the request, is reported.
    window_s: _Pos = session.WINDOW_S
    settle_s: _NonNeg = session.SETTLE_S

    @field_validator("rates")
    @classmethod
    def _names(cls, v: dict[str, float]) -> dict[str, float]:
        from synthair_companion.mavlink.dialect import mavlink

        for name in v:
            if not hasattr(mavlink, f"MAVLINK_MSG_ID_{name}"):
                raise ValueError(f"{name}: not a MAVLink message name")
        return v


class HealthSection(_Section):
    """``[health]``: the health line and the systemd watchdog."""

    #: Log a health line every this many seconds (wall clock); 0 disables.
    log_interval_s: _NonNeg = 10.0
    #: Watchdog: once the estimator has been stepping, no step for this long [s] while
    #: samples keep arriving means the pipeline is stuck: stop pinging WATCHDOG=1.
    stall_s: _Pos = 5.0
    #: An input (imu, attitude, velocity, pitot, ...) silent for this long [s] is stale.
    stale_s: _Pos = 2.0


class ServiceConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    #: Shipped profile name (config/<name>.toml) or a path to a profile TOML.
    profile: str = "kinematic"
    #: Estimator variant (default: the profile's).
    estimator: str | None = None
    #: Monitor thresholds (monitors/config.py).
    monitors: MonitorsSection = Field(default_factory=MonitorsSection)
    #: Vehicle id in Zenoh keys and payloads (``synthair/<vehicle_id>/...``). Unset:
    #: ``sysid<N>`` from the autopilot's system id (``mavlink.system_id`` when set,
    #: otherwise the first autopilot heard; Zenoh then starts once it is heard).
    vehicle_id: str | None = None
    mavlink: MavlinkSection = Field(default_factory=MavlinkSection)
    outputs: OutputsSection = Field(default_factory=OutputsSection)
    streams: StreamsSection = Field(default_factory=StreamsSection)
    health: HealthSection = Field(default_factory=HealthSection)
    #: Zenoh republishing (settings/zenoh.py).
    zenoh: ZenohSection = ZenohSection()

    def load_profile(self, base_dir: Path | None = None) -> Profile:
        p = Path(self.profile)
        if base_dir is not None and p.suffix and not p.is_absolute():
            p = base_dir / p
        return load_profile(p if p.suffix else self.profile)


#: Environment overrides: SYNTHAIR_<FIELD>, nested with "__", e.g.
#: SYNTHAIR_MAVLINK__LINKS='["serial:/dev/ttyS1:921600"]', SYNTHAIR_ZENOH__ENABLED=false,
#: SYNTHAIR_MONITORS__PITOT__HIGH__THRESHOLD=6. Complex values are JSON. They win over
#: the file, which wins over the defaults; an unknown name is an error, as in the file.
ENV_PREFIX = "SYNTHAIR_"
ENV_NESTED_DELIMITER = "__"
#: the project's variables under the same prefix that are not settings (the test
#: suite's ArduPilot SITL binary, README; the kernels' choice, compiled.py): ignored
#: here, not rejected
NOT_SETTINGS = frozenset({"ARDUPILOT_SITL", "KERNELS"})


@functools.cache
def _env_view() -> type:
    """pydantic-settings reads the environment with our prefix and nesting; the values
    are validated afterwards by ServiceConfig (so file and environment share one schema
    and one set of error messages). Defined at first use: a command that reads no
    configuration (``process --profile``) does not import pydantic-settings (and the
    asyncio it imports), a tenth of its start."""
    from pydantic_settings import BaseSettings, SettingsConfigDict

    class _EnvView(BaseSettings):
        model_config = SettingsConfigDict(env_prefix=ENV_PREFIX,
                                          env_nested_delimiter=ENV_NESTED_DELIMITER,
                                          extra="ignore", case_sensitive=False)

        profile: str | None = None
        estimator: str | None = None
        vehicle_id: str | None = None
        monitors: dict[str, Any] | None = None
        mavlink: dict[str, Any] | None = None
        outputs: dict[str, Any] | None = None
        streams: dict[str, Any] | None = None
        health: dict[str, Any] | None = None
        zenoh: dict[str, Any] | None = None

    return _EnvView


def environment_overrides(environ: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The SYNTHAIR_* variables as a nested dict (unknown top-level names rejected)."""
    env = dict(os.environ if environ is None else environ)
    known = {f.upper() for f in ServiceConfig.model_fields}
    for k in env:
        if k.upper().startswith(ENV_PREFIX) and k.upper()[len(ENV_PREFIX):] not in NOT_SETTINGS:
            top = k[len(ENV_PREFIX):].split(ENV_NESTED_DELIMITER)[0].upper()
            if top not in known:
                raise ValueError(f"environment {k}: unknown setting {top.lower()!r}")
    old = os.environ.copy()
    try:
        if environ is not None:  # the source reads os.environ when it is built
            os.environ.clear()
            os.environ.update(env)
        from pydantic_settings import EnvSettingsSource

        source = EnvSettingsSource(_env_view(), env_prefix=ENV_PREFIX,
                                   env_nested_delimiter=ENV_NESTED_DELIMITER,
                                   case_sensitive=False)
        data = source()
    finally:
        if environ is not None:
            os.environ.clear()
            os.environ.update(old)
    return {k: _decode_leaves(v) for k, v in data.items() if v is not None}


def _decode_leaves(v: Any) -> Any:
    """Inside a section the variables arrive as text: JSON values (lists, numbers,
    booleans) are decoded, anything else stays a string."""
    if isinstance(v, dict):
        return {k: _decode_leaves(x) for k, x in v.items()}
    if isinstance(v, str):
        try:
            return json.loads(v)
        except ValueError:
            return v
    return v


#: Tables that are one setting, not a section of settings: a file or the environment
#: that gives one replaces the default whole (a quadplane config's HIGHRES_IMU must not
#: come on top of the default RAW_IMU: both would be requested).
WHOLE_TABLES = frozenset({("streams", "rates")})


def _merge(base: dict, over: dict, at: tuple[str, ...] = ()) -> dict:
    out = dict(base)
    for k, v in over.items():
        here = (*at, k)
        if isinstance(v, dict) and isinstance(out.get(k), dict) and here not in WHOLE_TABLES:
            out[k] = _merge(out[k], v, here)
        else:
            out[k] = v
    return out


def flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    """The leaves of nested tables under dotted keys ({"a": {"b": 1}} -> {"a.b": 1}); an
    empty table has none (so it claims no setting)."""
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: d}


@dataclass
class LoadedConfig:
    profile: Profile
    config: ServiceConfig
    #: dotted setting -> "default" | "file" | "environment"
    sources: dict[str, str]
    path: Path | None


def load_service(path: Path | None = None,
                 environ: Mapping[str, str] | None = None) -> LoadedConfig:
    """Defaults <- file (service config, or a vehicle profile) <- environment."""
    file_data: dict = {}
    profile: Profile | None = None
    if path is not None:
        path = Path(path)
        data = read_toml(path)
        if "vehicle" in data:
            profile = profile_from_dict(data, source=str(path))
        else:
            file_data = data
    try:
        env_data = environment_overrides(environ)
    except ValueError as exc:
        raise ValueError(str(exc)) from exc
    # over the full defaults, so a partial table (one threshold of a criterion) keeps
    # the other defaults of that table
    merged = _merge(_merge(ServiceConfig().model_dump(mode="json"), file_data), env_data)
    where = str(path) if path is not None else "defaults"
    try:
        cfg = ServiceConfig.model_validate(merged)
    except ValidationError as exc:
        src = f"{where} + environment" if env_data else where
        raise ValueError(f"{src}: {format_validation_error(exc)}") from exc
    if cfg.estimator is not None and cfg.estimator not in ESTIMATORS:
        raise ValueError(f"{where}: estimator: unknown {cfg.estimator!r}")
    if profile is None:
        profile = cfg.load_profile(path.parent if path is not None else None)
    flat_file, flat_env = flatten(file_data), flatten(env_data)
    sources = {}
    for key in flatten(cfg.model_dump(mode="json")):
        if any(key == k or key.startswith(k + ".") for k in flat_env):
            sources[key] = "environment"
        elif any(key == k or key.startswith(k + ".") for k in flat_file):
            sources[key] = "file"
        else:
            sources[key] = "default"
    return LoadedConfig(profile, cfg, sources, path)


def check_run_files(cfg: ServiceConfig) -> None:
    """What ``synthair run`` reads at start besides the configuration, checked the way
    the daemon reads it: the signing key file (mavlink/signing.py's formats), relative
    to the working directory. ValueError naming the setting and the reason."""
    if cfg.mavlink.signing_key_file is not None:
        from synthair_companion.mavlink.signing import load_signing_key

        try:
            load_signing_key(cfg.mavlink.signing_key_file)
        except ValueError as exc:
            raise ValueError(f"mavlink.signing_key_file: {exc}") from exc


def load_config(path: Path) -> tuple[Profile, ServiceConfig]:
    """(profile, service config) from a service config or a profile file, with the
    environment overrides applied."""
    loaded = load_service(path)
    return loaded.profile, loaded.config
