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
the caller's sigma is at least that long-run sigma (pitot.PitotMonitor._lr_sigma).

``d`` is the residual minus a slow baseline (the estimator's bias), which is frozen
while the statistic is elevated so a slow fault is not absorbed into it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synthair_companion.compiled import njit


@dataclass(frozen=True, slots=True)
class GlrState:
    statistic: float
    slope_mps2: float
    error_mps: float
    onset_s: float


def glr_evaluate_py(t_abs: np.ndarray, d: np.ndarray, w: np.ndarray,
                    min_duration_s: float, sigma: float) -> tuple[float, float, float, float]:
    """max over onsets of L(t0), with its slope, error and onset (see the module text);
    numpy. ``t_abs`` [s], ``d`` [m/s], ``w`` the sample intervals [s]."""
    n = t_abs.shape[0]
    if n < 3:
        return 0.0, 0.0, 0.0, 0.0
    t = t_abs - t_abs[-1]  # relative times (<= 0) for numerical conditioning
    # suffix sums S_x[j] = sum_{i >= j} x_i of five series at once
    dw, tw = d * w, t * w
    a, b, c, e, f = np.cumsum(np.stack((dw * t, dw, tw * t, tw, w))[:, ::-1], axis=1)[:, ::-1]
    tj = t
    num = a - tj * b                     # sum d (t - tj) dt
    den = c - 2.0 * tj * e + tj * tj * f  # sum (t - tj)^2 dt
    # onsets at least min_duration_s old: a ramp fitted to a few samples is noise
    ok = (den > 1e-9) & (-tj >= min_duration_s)
    if not ok.any():
        return 0.0, 0.0, 0.0, 0.0
    lam = np.where(ok, num * num / np.where(ok, den, 1.0), 0.0) / (sigma * sigma)
    j = int(np.argmax(lam))
    slope = num[j] / den[j] if ok[j] else 0.0
    return float(lam[j]), float(slope), float(slope * -tj[j]), float(tj[j])


def _glr_evaluate_nb(t_abs, d, w, min_duration_s, sigma):
    """``glr_evaluate_py`` as one loop (compiled): the same additions in the same order
    (numpy's cumsum is sequential), so the same numbers
    (tests/acceptance/test_compiled_paths.py)."""
    n = t_abs.shape[0]
    if n < 3:
        return 0.0, 0.0, 0.0, 0.0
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
        return 0.0, 0.0, 0.0, 0.0
    best, best_j = lam_j[0], 0
    for j in range(1, n):
        if lam_j[j] > best:  # the first maximum, as np.argmax
            best, best_j = lam_j[j], j
    best_ok = ok_j[best_j]
    best_num, best_den = num_j[best_j], den_j[best_j]
    tj = t_abs[best_j] - t_last
    slope = best_num / best_den if best_ok else 0.0
    return best, slope, slope * -tj, tj


glr_evaluate = (njit(cache=True, nogil=True)(_glr_evaluate_nb) if njit is not None
                else glr_evaluate_py)


class RampGlr:
    """``eval_period_s``: the statistic is re-evaluated at most this often (10 Hz); a
    ramp test needs no more, and it keeps the cost per pitot sample small.
    ``min_duration_s``: only onsets at least this old are candidates.

    The window lives in three preallocated arrays (start/end indices, compacted when
    the start passes half the capacity), so an evaluation is one compiled call on
    array views instead of a conversion of deques (140 us a call, most of the pitot
    monitor's cost)."""

    def __init__(self, window_s: float, baseline_tau_s: float = 10.0,
                 eval_period_s: float = 0.1, min_duration_s: float = 1.2):
        self.window_s = window_s
        self.min_duration_s = min_duration_s
        self.eval_period_s = eval_period_s
        self._next_eval = -float("inf")
        self.baseline_tau_s = baseline_tau_s
        self._buf = np.empty((3, 256))  # rows: t [s], d [m/s], dt [s]
        self._i0 = 0
        self._i1 = 0
        self._last_t: float | None = None
        self.baseline: float | None = None
        self.last = GlrState(0.0, 0.0, 0.0, 0.0)

    def reset(self) -> None:
        self._i0 = self._i1 = 0
        self._last_t = None
        self.baseline = None
        self.last = GlrState(0.0, 0.0, 0.0, 0.0)
        self._next_eval = -float("inf")

    def _append(self, t_s: float, d: float, dt: float) -> None:
        buf = self._buf
        if self._i1 == buf.shape[1]:
            live = self._i1 - self._i0
            if self._i0 < buf.shape[1] // 2:  # more than half live: grow
                grown = np.empty((3, 2 * buf.shape[1]))
                grown[:, :live] = buf[:, self._i0:self._i1]
                self._buf = buf = grown
            else:
                buf[:, :live] = buf[:, self._i0:self._i1].copy()
            self._i0, self._i1 = 0, live
        i = self._i1
        buf[0, i] = t_s
        buf[1, i] = d
        buf[2, i] = dt
        self._i1 = i + 1
        self._last_t = t_s

    def update(self, t_s: float, residual: float, sigma: float, freeze_baseline: bool) -> GlrState:
        if self.baseline is None:
            self.baseline = residual
        prev_t = self._last_t
        dt = t_s - prev_t if prev_t is not None else 0.0
        if prev_t is not None and not 0.0 < dt < 1.0:
            self.reset()
            self.baseline = residual
            dt = 0.0
        self._append(t_s, residual - self.baseline, dt)
        t_row = self._buf[0]
        lo = t_s - self.window_s
        while self._i0 < self._i1 and t_row[self._i0] < lo:
            self._i0 += 1
        if t_s >= self._next_eval - 1e-9:
            self._next_eval = t_s + self.eval_period_s
            self.last = self._evaluate(sigma)
        st = self.last
        if not freeze_baseline and dt > 0:
            a = min(dt / self.baseline_tau_s, 1.0)
            self.baseline += a * (residual - self.baseline)
        return st

    def _evaluate(self, sigma: float) -> GlrState:
        i0, i1, buf = self._i0, self._i1, self._buf
        return GlrState(*glr_evaluate(buf[0, i0:i1], buf[1, i0:i1], buf[2, i0:i1],
                                      self.min_duration_s, sigma))
