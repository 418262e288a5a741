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

For the lift test's joint score (correlated over about a second, and a short flight
shows none of its tail at the target rate) ``rice_proposal`` extrapolates instead: the
rate of upcrossings of levels in the upper tail, fitted in the Gaussian-tail form of
Rice's formula, solved for the target rate.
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


#: Upcrossings one tail fit needs, in all, over at least TAIL_MIN_LEVELS levels.
TAIL_MIN_UPCROSSINGS = 10
TAIL_MIN_LEVELS = 3
#: Each tail fit takes TAIL_LEVELS levels from one of these percentiles of x to just
#: below its maximum. Where the fit starts moves the answer a lot on a short flight
#: (the real flight's lift score: 0.35-6 false alarms per hour at k_sigma 2.5), so all
#: three are fitted and the spread is reported.
TAIL_FROM_PERCENTILES = (90.0, 95.0, 97.5)
TAIL_LEVELS = 6
#: Longest interval between two samples that still counts as one run [s].
TAIL_MAX_GAP_S = 1.0


@dataclass
class TailProposal:
    """A threshold extrapolated from the rate of upcrossings (``rice_proposal``):
    ``proposed`` is the largest of the fits' levels for the target, ``proposed_low``
    the smallest; ``rates`` the fits' predicted upcrossings per flight hour at
    ``current`` (all None where no fit could be made); ``hours`` the data's."""

    name: str
    current: float
    proposed: float | None
    proposed_low: float | None
    rates: tuple[float, float] | None  # (lowest, highest) at ``current``
    hours: float
    note: str = ""


def upcrossings(series: list[SignalSeries], levels: list[float]) -> tuple[list[int], float]:
    """How often x crosses each level upwards, between samples at most TAIL_MAX_GAP_S
    apart, and the hours those runs cover."""
    counts = [0] * len(levels)
    seconds = 0.0
    for s in series:
        t, x = np.asarray(s.t), np.asarray(s.x)
        if len(t) < 2:
            continue
        dt = np.diff(t)
        run = (dt > 0) & (dt <= TAIL_MAX_GAP_S)
        seconds += float(dt[run].sum())
        for i, lev in enumerate(levels):
            counts[i] += int(np.sum(run & (x[:-1] < lev) & (x[1:] >= lev)))
    return counts, seconds / 3600.0


def _tail_fit(series: list[SignalSeries], lo: float, hi: float, current: float,
              target_p_hour: float) -> tuple[float, float, int] | None:
    """(level for the target, rate at current, upcrossings), or None."""
    levels = [float(v) for v in np.linspace(lo, lo + 0.95 * (hi - lo), TAIL_LEVELS)]
    counts, hours = upcrossings(series, levels)
    keep = [i for i, c in enumerate(counts) if c > 0]
    n = sum(counts[i] for i in keep)
    if len(keep) < TAIL_MIN_LEVELS or n < TAIL_MIN_UPCROSSINGS or hours <= 0:
        return None
    u2 = np.array([levels[i] ** 2 for i in keep])
    y = np.log(np.array([counts[i] for i in keep]) / hours)
    slope, icept = np.polyfit(u2, y, 1)
    if not slope < 0:
        return None
    level = math.sqrt(max((icept - math.log(target_p_hour)) / -slope, 0.0))
    return level, math.exp(icept + slope * current * current), n


def rice_proposal(name: str, series: list[SignalSeries], current: float,
                  target_p_hour: float) -> TailProposal:
    """The level x crosses upwards ``target_p_hour`` times per flight hour, extrapolated.

    For a stationary Gaussian process the rate of upcrossings of a level u is
    nu(u) = nu0 exp(-u^2 / (2 s^2)) (Rice's formula), so log nu is linear in u^2. The
    rates measured at levels over the upper tail are fitted in that form and solved
    for the target, once from each of TAIL_FROM_PERCENTILES. For signals too
    correlated for Eq. 39 and flights too short to see the target rate this is the
    only estimate there is: an extrapolation, not a certificate."""
    hours = upcrossings(series, [])[1]
    xs = np.concatenate([np.asarray(s.x) for s in series if s.x]) if any(
        s.x for s in series) else np.array([])
    if xs.size < 100:
        return TailProposal(name, current, None, None, None, hours,
                            "not enough samples for a tail fit")
    hi = float(xs.max())
    fits = [f for f in (_tail_fit(series, float(np.percentile(xs, q)), hi, current,
                                  target_p_hour) for q in TAIL_FROM_PERCENTILES) if f]
    if not fits:
        return TailProposal(name, current, None, None, None, hours,
                            f"fewer than {TAIL_MIN_UPCROSSINGS} upcrossings over "
                            f"{TAIL_MIN_LEVELS} levels of the tail: no fit")
    levels = [f[0] for f in fits]
    rates = [f[1] for f in fits]
    n = max(f[2] for f in fits)
    return TailProposal(
        name, current, max(levels), min(levels), (min(rates), max(rates)), hours,
        f"{len(fits)} tail fits (Rice's formula) on up to {n} upcrossings in "
        f"{hours * 60:.1f} min: an estimate, not a certificate; more healthy flight "
        "narrows the spread")


def flight_hours(series: list[SignalSeries]) -> float:
    return sum((s.t[-1] - s.t[0]) for s in series if len(s.t) > 1) / 3600.0


def finite(x: float) -> bool:
    return x is not None and math.isfinite(x)
