"""GLR test for a ramp of unknown onset (Hansen, Blanke & Adrian 2010, paper ref. [24]).

Healthy:  d(t) = e(t)                      e ~ white, variance sigma^2 per second
Faulty:   d(t) = e(t) + s (t - t0), t >= t0 (s, t0 unknown)

For each candidate onset t0 within the last ``window_s`` the maximum-likelihood slope
and the log-likelihood ratio are, with tau = t - t0 and the samples weighted by their
interval dt (so the statistic does not depend on the sample rate):

    s_hat(t0) = sum(d tau dt) / sum(tau^2 dt)
    L(t0)     = sum(d tau dt)^2 / (sigma^2 sum(tau^2 dt))

The test statistic is max over t0 of L. All candidate onsets are evaluated at once from
suffix sums, O(window) per sample.

A residual correlated over T seconds has the variance per second 2 T s^2 (s its RMS):
the caller's sigma is at least that long-run sigma (residual.glr_sigma).

``d`` is the residual minus a slow baseline (the estimator's bias), which is frozen
while the statistic is elevated so a slow fault is not absorbed into it. The test
assumes d has zero mean when healthy, so a wrong baseline is a ramp to it, and a frozen
one cannot heal itself: the baseline (re)starts as the running mean of the residual
since the (re)start (the estimator's bias may have moved during a suspension, a sensor
fault's for one), is not frozen until it has learnt ``BASELINE_TAU_S`` (frozen on its
first noisy sample, it once stayed 3.3 m/s wrong for 110 s), and a freeze by the
statistic ends after ``FREEZE_MAX_WINDOWS`` windows: a ramp the window can see
is judged within one, so a statistic elevated for longer says the baseline is what is
wrong. (While the monitor holds it, a fault latched, it learns nothing.)

The ``glr`` criterion of the pitot monitor (GlrSection) is this module's unit: its
configuration and state arrays (``glr_config``, ``glr_state``), the window (a separate
5 x n array: rows t [s], d [m/s], dt [s], the synthetic airspeed and the filtered pitot
reading [m/s]; a list of five lists where numba does not run, so that ``glr_evaluate``
reads Python floats), ``glr_update`` on every sample and ``glr_hit``. Plain Python,
compiled with the other pitot units.

Isolation (paper Table 4's logic: a failed sensor disturbs its own signal): the ramp is
the pitot's only if, since the fitted ramp's onset, the filtered pitot reading has moved
at least as far as the synthetic airspeed. A model input that fails (an accelerometer
bias, a halved RPM) ramps the residual by moving the estimate; judged since the two
last agreed within half the high threshold instead, the estimate had already moved
most of its way there and the pitot's gusts outweighed the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from synthair_companion.compiled import jit_together
from synthair_companion.monitors.config import GlrSection
from synthair_companion.monitors.criteria import pmin


@dataclass(frozen=True, slots=True)
class GlrState:
    statistic: float
    slope_mps2: float
    error_mps: float
    onset_s: float


def glr_evaluate(t_abs, d, w, min_duration_s, sigma):
    """max over onsets of L(t0), with its slope, error and onset (see the module text):
    (statistic, slope [m/s^2], error now [m/s], onset [s, <= 0], the onset's index in
    ``t_abs``). ``t_abs`` [s], ``d``
    [m/s], ``w`` the sample intervals [s]; the onsets' suffix sums in one backward loop,
    times relative to the last sample (numerical conditioning); only onsets at least
    ``min_duration_s`` old are candidates (a ramp fitted to a few samples is noise)."""
    n = len(t_abs)
    if n < 3:
        return 0.0, 0.0, 0.0, 0.0, 0
    t_last = t_abs[n - 1]
    a = b = c = e = f = 0.0
    any_ok = False
    lam_j = np.empty(n)
    num_j = np.empty(n)
    den_j = np.empty(n)
    ok_j = np.zeros(n, dtype=np.bool_)
    for j in range(n - 1, -1, -1):
        tj = t_abs[j] - t_last
        dw = d[j] * w[j]
        tw = tj * w[j]
        a += dw * tj
        b += dw
        c += tw * tj
        e += tw
        f += w[j]
        num = a - tj * b
        den = c - 2.0 * tj * e + tj * tj * f
        ok = (den > 1e-9) and (-tj >= min_duration_s)
        num_j[j] = num
        den_j[j] = den
        ok_j[j] = ok
        lam_j[j] = (num * num / den) / (sigma * sigma) if ok else 0.0
        any_ok = any_ok or ok
    if not any_ok:
        return 0.0, 0.0, 0.0, 0.0, 0
    best, best_j = lam_j[0], 0
    for j in range(1, n):
        if lam_j[j] > best:  # the first maximum, as np.argmax
            best, best_j = lam_j[j], j
    best_ok = ok_j[best_j]
    best_num, best_den = num_j[best_j], den_j[best_j]
    tj = t_abs[best_j] - t_last
    slope = best_num / best_den if best_ok else 0.0
    return best, slope, slope * -tj, tj, best_j


#: The ramp test's constants: the residual's slow baseline [s], how often the statistic
#: is evaluated [s] (a ramp test needs no more than 10 Hz, and it keeps the cost per
#: sample small), the youngest candidate onset [s], and the first capacity of the
#: window array [samples].
BASELINE_TAU_S = 10.0
EVAL_PERIOD_S = 0.1
MIN_DURATION_S = 1.2
WINDOW_COLUMNS = 256
#: the window's rows: t, d, dt, the synthetic airspeed, the filtered pitot reading
WINDOW_ROWS = 5
#: The longest a freeze of the baseline lasts, in windows (``window_s``).
FREEZE_MAX_WINDOWS = 2.0

# ---------------------------------------------------------------- state layout
(S_I0, S_I1, S_LAST_T, S_HAVE_LAST_T, S_BASELINE, S_HAVE_BASELINE, S_STATISTIC, S_SLOPE,
 S_ERROR, S_ONSET, S_NEXT_EVAL, S_THRESHOLD, S_LEARNT, S_FROZEN, S_ONSET_SYN,
 S_ONSET_PITOT) = range(16)
# S_I0, S_I1: the window's live columns; S_THRESHOLD: the last hit's; S_LEARNT: how long
# the baseline has learnt [s, at most BASELINE_TAU_S]; S_FROZEN: how long it has been
# frozen without a break [s]; S_ONSET_SYN, S_ONSET_PITOT: the synthetic airspeed and the
# filtered pitot reading at the fitted onset [m/s]
N_STATE = 16
STATE = {"i0": S_I0, "i1": S_I1, "last_t": S_LAST_T, "have_last_t": S_HAVE_LAST_T,
         "baseline": S_BASELINE, "have_baseline": S_HAVE_BASELINE,
         "statistic": S_STATISTIC, "slope": S_SLOPE, "error": S_ERROR, "onset": S_ONSET,
         "next_eval": S_NEXT_EVAL, "threshold": S_THRESHOLD, "learnt": S_LEARNT,
         "frozen": S_FROZEN, "onset_syn": S_ONSET_SYN, "onset_pitot": S_ONSET_PITOT}

# ---------------------------------------------------------------- configuration layout
(C_ENABLED, C_THRESHOLD, C_BOTH, C_MIN_RATE, C_MIN_ERROR, C_WINDOW, C_BASELINE_TAU,
 C_PERIOD, C_MIN_DURATION, C_FREEZE_MAX) = range(10)
N_CONFIG = 10
CONFIG = {"enabled": C_ENABLED, "threshold": C_THRESHOLD, "both": C_BOTH,
          "min_rate": C_MIN_RATE, "min_error": C_MIN_ERROR, "window": C_WINDOW,
          "baseline_tau": C_BASELINE_TAU, "period": C_PERIOD,
          "min_duration": C_MIN_DURATION, "freeze_max": C_FREEZE_MAX}


def glr_config(cfg: GlrSection) -> np.ndarray:
    """The configuration array of ``[monitors.pitot.glr]`` and the constants above
    (``noise_mps`` is the residual's noise floor: residual.residual_config)."""
    c = np.zeros(N_CONFIG)
    c[C_ENABLED] = 1.0 if cfg.enabled else 0.0
    c[C_THRESHOLD] = cfg.threshold
    c[C_BOTH] = 1.0 if cfg.direction == "both" else 0.0
    c[C_MIN_RATE] = cfg.min_rate_mps2
    c[C_MIN_ERROR] = cfg.min_error_mps
    c[C_WINDOW] = cfg.window_s
    c[C_BASELINE_TAU] = BASELINE_TAU_S
    c[C_PERIOD] = EVAL_PERIOD_S
    c[C_MIN_DURATION] = MIN_DURATION_S
    c[C_FREEZE_MAX] = FREEZE_MAX_WINDOWS * cfg.window_s
    return c


def glr_state() -> np.ndarray:
    """A fresh state: an empty window, no baseline, the first evaluation due now."""
    s = np.zeros(N_STATE)
    s[S_NEXT_EVAL] = -math.inf
    return s


def glr_window_array(plain: bool):
    """A fresh window array: WINDOW_ROWS x WINDOW_COLUMNS, lists where ``plain``."""
    if plain:
        return [[0.0] * WINDOW_COLUMNS for _ in range(WINDOW_ROWS)]
    return np.empty((WINDOW_ROWS, WINDOW_COLUMNS))


def glr_reset(s):
    """The ramp GLR starts afresh: an empty window, the baseline learnt again from the
    next sample on (a running mean, not frozen until it has learnt BASELINE_TAU_S)."""
    s[S_I0] = 0.0
    s[S_I1] = 0.0
    s[S_HAVE_LAST_T] = 0.0
    s[S_HAVE_BASELINE] = 0.0
    s[S_LEARNT] = 0.0
    s[S_FROZEN] = 0.0
    s[S_STATISTIC] = 0.0
    s[S_SLOPE] = 0.0
    s[S_ERROR] = 0.0
    s[S_ONSET] = 0.0
    s[S_NEXT_EVAL] = -math.inf


def glr_full(s, buf):
    """The window array has no free column (``make_room`` first)."""
    return s[S_I1] >= len(buf[0])


def glr_elevated(s, c):
    """The statistic is above a third of the threshold (the baseline freezes)."""
    return s[S_STATISTIC] > c[C_THRESHOLD] / 3


def glr_update(s, c, buf, t_s, residual, airspeed, sigma, hold):
    """One sample: append d = r - baseline (and the synthetic ``airspeed`` and the
    filtered pitot reading r + airspeed) to the window, trim it to ``window_s``,
    evaluate every ``eval_period_s`` (``glr_evaluate``; the fitted onset's airspeed and
    reading kept for ``glr_hit``), and follow the baseline: a
    running mean over what it has learnt, up to BASELINE_TAU_S, then a low-pass of that
    time constant. Not while ``hold`` (the caller's: a fault latched, no verdict), nor
    while the statistic is elevated (``glr_elevated``: a slow fault is not absorbed),
    but that freeze only once it has learnt BASELINE_TAU_S and for at most
    ``C_FREEZE_MAX`` at a stretch (the module text). ``buf`` has a free column (the
    caller checks ``glr_full``)."""
    if s[S_HAVE_BASELINE] == 0.0:
        s[S_BASELINE], s[S_HAVE_BASELINE], s[S_LEARNT] = residual, 1.0, 0.0
    have_prev = s[S_HAVE_LAST_T] != 0.0
    dt = t_s - s[S_LAST_T] if have_prev else 0.0
    if have_prev and not (0.0 < dt and dt < 1.0):
        glr_reset(s)
        dt = 0.0
    bt, bd, bw, ba, bp = buf[0], buf[1], buf[2], buf[3], buf[4]
    i = int(s[S_I1])
    bt[i] = t_s
    bd[i] = residual - s[S_BASELINE]
    bw[i] = dt
    ba[i] = airspeed
    bp[i] = residual + airspeed
    i1 = i + 1
    s[S_I1] = i1
    s[S_LAST_T], s[S_HAVE_LAST_T] = t_s, 1.0
    lo = t_s - c[C_WINDOW]
    i0 = int(s[S_I0])
    while i0 < i1 and bt[i0] < lo:
        i0 += 1
    s[S_I0] = i0
    if t_s >= s[S_NEXT_EVAL] - 1e-9:
        s[S_NEXT_EVAL] = t_s + c[C_PERIOD]
        lam, slope, err, onset, j = glr_evaluate(bt[i0:i1], bd[i0:i1], bw[i0:i1],
                                                 c[C_MIN_DURATION], sigma)
        s[S_STATISTIC], s[S_SLOPE], s[S_ERROR], s[S_ONSET] = lam, slope, err, onset
        s[S_ONSET_SYN], s[S_ONSET_PITOT] = ba[i0 + j], bp[i0 + j]
    if hold or not dt > 0:
        return
    if glr_elevated(s, c) and s[S_LEARNT] >= c[C_BASELINE_TAU]:
        s[S_FROZEN] += dt
    else:
        s[S_FROZEN] = 0.0
    if s[S_FROZEN] == 0.0 or s[S_FROZEN] > c[C_FREEZE_MAX]:
        s[S_LEARNT] = pmin(s[S_LEARNT] + dt, c[C_BASELINE_TAU])
        a = pmin(dt / s[S_LEARNT], 1.0)
        s[S_BASELINE] += a * (residual - s[S_BASELINE])


def glr_hit(s, c, rf, airspeed, converging):
    """The criterion fires: the statistic at least the threshold, the fitted ramp fast
    and large enough, and visible in the filtered residual now (same sign, large
    enough), the pitot's (the module text: since the onset the filtered reading
    rf + ``airspeed`` moved at least as far as the synthetic ``airspeed``); a rising one
    only with ``direction = "both"``. The threshold is kept for the event. It does not
    grow with the derivative threshold: that grows with the residual's broadband noise,
    which sigma (residual.glr_sigma) already holds. It judges from the first verdict:
    until the residual's noise is known, sigma holds the configured floor, which is
    what the floor is for (a ramp early in the verdicts is still a ramp)."""
    h = c[C_THRESHOLD]
    slope = s[S_SLOPE]
    dev = rf - (s[S_BASELINE] if s[S_HAVE_BASELINE] != 0.0 else rf)
    hit = (c[C_ENABLED] != 0.0 and not converging and s[S_STATISTIC] >= h
           and abs(slope) >= c[C_MIN_RATE] and abs(s[S_ERROR]) >= c[C_MIN_ERROR]
           and dev * slope > 0 and abs(dev) >= c[C_MIN_ERROR]
           and abs(rf + airspeed - s[S_ONSET_PITOT]) >= abs(airspeed - s[S_ONSET_SYN])
           and (c[C_BOTH] != 0.0 or slope < 0))
    if hit:
        s[S_THRESHOLD] = h
    return hit


_JIT = jit_together(globals(), ("glr_evaluate", "glr_reset", "glr_full", "glr_elevated",
                                "glr_update", "glr_hit"))


def make_room(s, buf):
    """The window array with its live columns moved to the front and at least one
    free column after them (a new, doubled array when more than half is live)."""
    i0, i1 = int(s[S_I0]), int(s[S_I1])
    live, n = i1 - i0, len(buf[0])
    if isinstance(buf, list):
        size = 2 * n if i0 < n // 2 else n
        buf = [row[i0:i1] + [0.0] * (size - live) for row in buf]
    elif i0 < n // 2:
        grown = np.empty((WINDOW_ROWS, 2 * n))
        grown[:, :live] = buf[:, i0:i1]
        buf = grown
    else:
        buf[:, :live] = buf[:, i0:i1].copy()
    s[S_I0], s[S_I1] = 0.0, float(live)
    return buf


def window(s, buf) -> np.ndarray:
    """The window: rows t [s], d [m/s], dt [s], airspeed, pitot [m/s] of the last
    ``window_s``."""
    return np.array([row[int(s[S_I0]):int(s[S_I1])] for row in buf])


def glr_detail(s) -> dict:
    """What a ``glr`` event reports, from the state of the sample that fired."""
    return {"glr_statistic": float(s[S_STATISTIC]), "glr_threshold": float(s[S_THRESHOLD]),
            "ramp_rate_mps2": float(s[S_SLOPE]), "ramp_error_mps": float(s[S_ERROR])}


def glr_held(s) -> float:
    """How long the fitted ramp has run [s] (the onset's age)."""
    return float(-s[S_ONSET])


class GlrView:
    """The ramp GLR's readings (read-only)."""

    __slots__ = ("_st",)

    def __init__(self, st):
        self._st = st

    @property
    def baseline(self) -> float | None:
        st = self._st
        return float(st[S_BASELINE]) if st[S_HAVE_BASELINE] else None

    @property
    def last(self) -> GlrState:
        st = self._st
        return GlrState(float(st[S_STATISTIC]), float(st[S_SLOPE]), float(st[S_ERROR]),
                        float(st[S_ONSET]))
