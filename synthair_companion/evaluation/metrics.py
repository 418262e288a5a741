"""Airspeed accuracy against a reference (pitot or simulator truth)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ErrorStats:
    n: int
    rms: float
    mean: float
    max_abs: float

    def __str__(self) -> str:
        if self.n == 0:
            return "n/a (no samples)"
        return f"RMS {self.rms:.2f} m/s, mean {self.mean:+.2f} m/s, max {self.max_abs:.2f} m/s"


def error_stats(estimate: np.ndarray, reference: np.ndarray) -> ErrorStats:
    """Statistics of estimate - reference over the finite pairs."""
    e = np.asarray(estimate, float) - np.asarray(reference, float)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return ErrorStats(0, math.nan, math.nan, math.nan)
    return ErrorStats(int(e.size), float(np.sqrt(np.mean(e * e))), float(e.mean()),
                      float(np.abs(e).max()))


def wind_triangle_airspeed(ground_ned: np.ndarray, wind_ned: np.ndarray) -> np.ndarray:
    """|v_ground - wind| per row (ArduPilot's synthetic airspeed), NaN where missing."""
    return np.linalg.norm(np.asarray(ground_ned, float) - np.asarray(wind_ned, float), axis=1)
