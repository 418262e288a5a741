"""JSON payloads of the Zenoh keys (design.md "Zenoh keys"), as pydantic models.

Every payload carries ``version`` (:data:`SCHEMA_VERSION`, bumped on an incompatible
change), ``vehicle_id`` and ``t_s`` (seconds since the Unix epoch; for airdata and events
on the log's own time base, like the ``process`` CSV). SI units throughout, NED for the
wind. ``synthair schema`` prints their JSON Schema so consumers can generate types.

This module never imports zenoh.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

#: Version of the payload schemas (every payload's ``version`` field).
SCHEMA_VERSION = 1

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class _Payload(BaseModel):
    model_config = ConfigDict(extra="forbid")

    version: int = Field(default=SCHEMA_VERSION, description="payload schema version")
    vehicle_id: str = Field(description="vehicle id (config, or the autopilot's system id)")
    t_s: float = Field(description="time [s since the Unix epoch]")


class AirdataPayload(_Payload):
    """``<prefix>/airdata``: the estimate at each output step."""

    t_s: float = Field(description="step time [s since the Unix epoch, log time base]")
    airspeed_mps: float = Field(description="synthetic true airspeed (no pitot) [m/s]")
    airspeed_sigma_mps: float = Field(description="1-sigma of airspeed_mps [m/s]")
    pitot_tas_mps: float | None = Field(
        default=None, description="pitot true airspeed in use [m/s]; null if none")
    pitot_residual_mps: float | None = Field(
        default=None, description="pitot minus synthetic airspeed [m/s]; null if no pitot")
    wind_ned_mps: Vec3 = Field(description="wind north, east, down [m/s]")
    wind_var: Vec3 = Field(description="variance of wind_ned_mps [(m/s)^2]")
    alpha_deg: float = Field(description="angle of attack [deg]")
    beta_deg: float = Field(description="sideslip angle [deg]")
    valid: bool = Field(description="the estimate is usable (converged and observable)")
    converging: bool = Field(description="the filter is in its quick-convergence phase")
    used: list[str] = Field(
        default_factory=list, description="measurements fused at this step (gnss_n, ...)")
    faults: dict[str, int] = Field(
        default_factory=dict, description="monitor state per fault kind, 0/1")


class EventPayload(_Payload):
    """``<prefix>/events``: one fault transition (the content of the JSONL events)."""

    t_s: float = Field(description="transition time [s since the Unix epoch, log time base]")
    kind: str = Field(description="pitot_fault | gnss_fault | accel_fault | rpm_fault | ...")
    state: Literal["detected", "cleared"]
    stage: Literal["suspect", "failed"] = Field(
        default="failed", description="suspect: a warning, nothing changes; failed: the "
        "confirmed fault and its action (PITOT_FLT 1, exclusion). A missing stage is failed")
    criterion: str = Field(description="the criterion that decided the transition")
    detail: dict[str, Any] = Field(default_factory=dict, description="criterion values")


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class InputHealth(_Open):
    """Freshness and rate of one input stream (imu, attitude, gnss, pitot, ...)."""

    age_s: float | None = Field(default=None, description="time since the last sample [s]")
    rate_hz: float | None = Field(default=None, description="recent sample rate [Hz]")


class LinkHealth(_Open):
    """State and counters of one MAVLink link."""

    state: str = Field(default="unknown", description="e.g. up, down, connecting")
    counters: dict[str, int | float] = Field(default_factory=dict)


class EstimatorHealth(_Open):
    running: bool = False
    converged: bool = False
    steps: int = 0


class ZenohStats(_Open):
    """:meth:`ZenohPublisher.stats` (filled in by the publisher)."""

    published: dict[str, int] = Field(default_factory=dict, description="samples put, per key")
    dropped: dict[str, int] = Field(
        default_factory=dict, description="samples dropped from a full send queue, per key")
    decimated: int = Field(default=0, description="airdata steps skipped by airdata_hz")
    queries_answered: int = 0
    errors: int = Field(default=0, description="failed puts or replies")


class HealthPayload(_Payload):
    """``<prefix>/health`` (health_hz, 1 Hz by default). Free-form beyond these fields."""

    model_config = ConfigDict(extra="allow")

    t_s: float = Field(description="wall-clock time [s since the Unix epoch]")
    inputs: dict[str, InputHealth] = Field(default_factory=dict)
    links: dict[str, LinkHealth] = Field(default_factory=dict)
    counters: dict[str, int | float] = Field(default_factory=dict)
    estimator: EstimatorHealth = Field(default_factory=EstimatorHealth)
    zenoh: ZenohStats | None = None


class StatePayload(_Payload):
    """Reply of the queryable ``<prefix>/state``: the latest estimate and health."""

    t_s: float = Field(description="time of the reply [s since the Unix epoch, wall clock]")
    airdata: AirdataPayload | None = None
    health: HealthPayload | None = None


#: key suffix -> model (what ``synthair schema`` prints).
PAYLOADS: dict[str, type[_Payload]] = {
    "airdata": AirdataPayload,
    "events": EventPayload,
    "health": HealthPayload,
    "state": StatePayload,
}


def _opt(v: float | None) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def airdata_from_result(res, vehicle_id: str) -> AirdataPayload:
    """The airdata payload of a :class:`synthair_companion.core.pipeline.StepResult`."""
    pitot = _opt(res.pitot_tas_mps)
    return AirdataPayload(
        vehicle_id=str(vehicle_id),
        t_s=res.t_s,
        airspeed_mps=res.airspeed_mps,
        airspeed_sigma_mps=res.airspeed_sigma_mps,
        pitot_tas_mps=pitot,
        pitot_residual_mps=None if pitot is None else pitot - res.airspeed_mps,
        wind_ned_mps=list(res.wind_ned_mps),
        wind_var=list(res.wind_var),
        alpha_deg=res.alpha_deg,
        beta_deg=res.beta_deg,
        valid=bool(res.valid),
        converging=bool(res.converging),
        used=list(res.used),
        faults={k: int(v) for k, v in res.faults.items()},
    )


def event_payload(event, vehicle_id: str) -> EventPayload:
    """The events payload of a :class:`synthair_companion.monitors.events.Event`."""
    return EventPayload(vehicle_id=str(vehicle_id), **event.to_dict())


def json_schemas() -> dict[str, dict[str, Any]]:
    """key suffix -> JSON Schema of its payload."""
    return {name: model.model_json_schema() for name, model in PAYLOADS.items()}
