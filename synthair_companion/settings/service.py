"""Service configuration: what a deployment sets in one TOML file.

The vehicle profile is referenced by name or path (``profile = "vsqp"``); monitors'
thresholds live in ``[monitors]`` (defaults in monitors/config.py). A file that has a
``[vehicle]`` table is a vehicle profile, and is accepted wherever a service config
is (``--config``), with default monitors.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from synthair_companion.monitors.config import MonitorsSection
from synthair_companion.settings.profile import (
    ESTIMATORS,
    Profile,
    format_validation_error,
    load_profile,
    profile_from_dict,
)


class ServiceConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    #: Shipped profile name (config/<name>.toml) or a path to a profile TOML.
    profile: str = "kinematic"
    estimator: str | None = None
    monitors: MonitorsSection = Field(default_factory=MonitorsSection)

    def load_profile(self, base_dir: Path | None = None) -> Profile:
        p = Path(self.profile)
        if base_dir is not None and p.suffix and not p.is_absolute():
            p = base_dir / p
        return load_profile(p if p.suffix else self.profile)


def read_toml(path: Path) -> dict:
    try:
        with Path(path).open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ValueError(f"{path}: no such file") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: invalid TOML: {exc}") from exc


def load_config(path: Path) -> tuple[Profile, ServiceConfig]:
    """(profile, service config) from a service config or a profile file."""
    path = Path(path)
    data = read_toml(path)
    if "vehicle" in data:
        return profile_from_dict(data, source=str(path)), ServiceConfig()
    try:
        cfg = ServiceConfig.model_validate(data)
    except ValidationError as exc:
        raise ValueError(f"{path}: {format_validation_error(exc)}") from exc
    if cfg.estimator is not None and cfg.estimator not in ESTIMATORS:
        raise ValueError(f"{path}: estimator: unknown {cfg.estimator!r}")
    return cfg.load_profile(path.parent), cfg
