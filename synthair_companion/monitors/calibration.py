"""Threshold calibration from healthy flights (paper VI.A, Eq. 39-40).

For a signal x sampled at f [Hz] (the filtered pitot residual, its derivative, the
GNSS innovation norm), a criterion "|x| >= Z held for T" fires falsely with

    p_seq = p_single(Z) ** (f T)                      (Eq. 39, independent samples)
    p_h   = 1 - (1 - p_seq) ** (T_h f)                (Eq. 40, T_h = 1 hour)

p_single(Z) is the empirical exceedance probability of the healthy data. Eq. 39 holds
only for uncorrelated samples: the paper found the residual's own autocorrelation too
high for it (its derivative is fine). Where the lag-one autocorrelation exceeds
``MAX_INDEPENDENT_AUTOCORR`` this module says so and uses the empirical rate instead:
the number of times per flight hour the criterion actually fired on the healthy
flights, and a threshold above the largest level any healthy run held for T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: Above this lag-one autocorrelation, samples are not independent enough for Eq. 39.
MAX_INDEPENDENT_AUTOCORR = 0.5
#: Margin on the largest healthy sustained level, for the empirical fallback.
EMPIRICAL_MARGIN = 1.25


@dataclass
class SignalSeries:
    """One signal of one flight, sampled where a monitor would judge."""

    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)


@dataclass
class Proposal:
    name: str
    time_s: float
    threshold: float
    method: str  # "eq39-40" or "empirical"
    p_hour: float | None  # predicted false detections per flight hour (Eq. 40)
    autocorr_lag1: float
    rate_hz: float
    samples: int
    percentiles: dict[str, float]
    note: str = ""


def autocorrelation(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    d = float(x @ x)
    return float(x[:-lag] @ x[lag:] / d) if d > 0 and 0 < lag < len(x) else 0.0


def p_single(abs_x: np.ndarray, z: float) -> float:
    return float(np.mean(abs_x >= z))


def p_hour(ps: float, rate_hz: float, time_s: float, hours: float = 1.0) -> float:
    """Eq. 39-40."""
    p_seq = ps ** max(rate_hz * time_s, 1.0)
    return 1.0 - (1.0 - p_seq) ** (hours * 3600.0 * rate_hz)


def max_sustained(series: list[SignalSeries], time_s: float) -> float:
    """Largest level that |x| stayed at or above for time_s, over all flights, with the
    persistence rule of the monitors (each sample stands for the interval since the
    previous one): over every window of consecutive samples spanning time_s."""
    best = 0.0
    for s in series:
        t, x = np.asarray(s.t), np.abs(np.asarray(s.x))
        for i in range(1, len(t)):
            j = i
            # extend back until the samples j..i cover time_s (from t[j-1] to t[i])
            while j > 1 and t[i] - t[j - 1] < time_s - 1e-9:
                j -= 1
            if t[i] - t[j - 1] >= time_s - 1e-9 and t[i] - t[j - 1] < 10 * time_s + 1.0:
                best = max(best, float(x[j:i + 1].min()))
    return best


def propose(name: str, series: list[SignalSeries], time_s: float, target_p_hour: float,
            floor: float = 0.0) -> Proposal:
    xs = np.concatenate([np.abs(np.asarray(s.x)) for s in series if s.x])
    dts = np.concatenate([np.diff(s.t) for s in series if len(s.t) > 1])
    rate = 1.0 / float(np.median(dts))
    ac = float(np.mean([autocorrelation(np.asarray(s.x), 1) for s in series if len(s.x) > 10]))
    pct = {f"p{q}": float(np.percentile(xs, q)) for q in (50, 90, 99, 99.9)}
    pct["max"] = float(xs.max())
    if ac <= MAX_INDEPENDENT_AUTOCORR:
        # smallest Z whose Eq. 40 rate meets the target, from the empirical p_single
        zs = np.unique(np.concatenate([xs, [xs.max() * 1.01]]))
        ok = [z for z in zs if p_hour(p_single(xs, z), rate, time_s) <= target_p_hour]
        z = max(float(ok[0]) if ok else float(zs[-1]), floor)
        note = ""
        if p_single(xs, z) == 0.0:
            note = ("the target is below what this much data resolves: the threshold is the "
                    "largest healthy value; fly more healthy hours for a sharper estimate")
        return Proposal(name, time_s, z, "eq39-40", p_hour(p_single(xs, z), rate, time_s), ac,
                        rate, len(xs), pct, note)
    held = max_sustained(series, time_s)
    z = max(EMPIRICAL_MARGIN * held, floor)
    hours = flight_hours(series)
    note = (f"lag-1 autocorrelation {ac:.2f} > {MAX_INDEPENDENT_AUTOCORR}: Eq. 39 assumes "
            "independent samples and would underestimate false alarms, so the rate is "
            f"empirical: the largest level a healthy flight held for {time_s:g} s is "
            f"{held:.2f}; {EMPIRICAL_MARGIN:.2f} x that, and no lower than the current "
            f"{floor:g}, gives 0 false detections in {hours:.2f} h of data, which bounds "
            f"the rate below {3.0 / max(hours, 1e-9):.3g} per flight hour (95 %) only")
    return Proposal(name, time_s, z, "empirical", None, ac, rate, len(xs), pct, note)


def flight_hours(series: list[SignalSeries]) -> float:
    return sum((s.t[-1] - s.t[0]) for s in series if len(s.t) > 1) / 3600.0


def finite(x: float) -> bool:
    return x is not None and math.isfinite(x)
