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

``d`` is the residual minus a slow baseline (the estimator's bias), which is frozen
while the statistic is elevated so a slow fault is not absorbed into it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class GlrState:
    statistic: float
    slope_mps2: float
    error_mps: float
    onset_s: float


class RampGlr:
    """``eval_period_s``: the statistic is re-evaluated at most this often (10 Hz); a
    ramp test needs no more, and it keeps the cost per pitot sample small.
    ``min_duration_s``: only onsets at least this old are candidates."""

    def __init__(self, window_s: float, baseline_tau_s: float = 10.0,
                 eval_period_s: float = 0.1, min_duration_s: float = 1.2):
        self.window_s = window_s
        self.min_duration_s = min_duration_s
        self.eval_period_s = eval_period_s
        self._next_eval = -float("inf")
        self.baseline_tau_s = baseline_tau_s
        self._t: deque[float] = deque()
        self._d: deque[float] = deque()
        self._dt: deque[float] = deque()
        self.baseline: float | None = None
        self.last = GlrState(0.0, 0.0, 0.0, 0.0)

    def reset(self) -> None:
        self._t.clear()
        self._d.clear()
        self._dt.clear()
        self.baseline = None
        self.last = GlrState(0.0, 0.0, 0.0, 0.0)
        self._next_eval = -float("inf")

    def update(self, t_s: float, residual: float, sigma: float, freeze_baseline: bool) -> GlrState:
        if self.baseline is None:
            self.baseline = residual
        prev_t = self._t[-1] if self._t else None
        dt = t_s - prev_t if prev_t is not None else 0.0
        if prev_t is not None and not 0.0 < dt < 1.0:
            self.reset()
            self.baseline = residual
            dt = 0.0
        self._t.append(t_s)
        self._d.append(residual - self.baseline)
        self._dt.append(dt)
        while self._t and self._t[0] < t_s - self.window_s:
            self._t.popleft()
            self._d.popleft()
            self._dt.popleft()
        if t_s >= self._next_eval - 1e-9:
            self._next_eval = t_s + self.eval_period_s
            self.last = self._evaluate(sigma)
        st = self.last
        if not freeze_baseline and dt > 0:
            a = min(dt / self.baseline_tau_s, 1.0)
            self.baseline += a * (residual - self.baseline)
        return st

    def _evaluate(self, sigma: float) -> GlrState:
        n = len(self._t)
        if n < 3:
            return GlrState(0.0, 0.0, 0.0, 0.0)
        t = np.fromiter(self._t, float, n)
        t = t - t[-1]  # relative times (<= 0) for numerical conditioning
        d = np.fromiter(self._d, float, n)
        w = np.fromiter(self._dt, float, n)
        # suffix sums S_x[j] = sum_{i >= j} x_i of five series at once
        dw, tw = d * w, t * w
        a, b, c, e, f = np.cumsum(np.stack((dw * t, dw, tw * t, tw, w))[:, ::-1], axis=1)[:, ::-1]
        tj = t
        num = a - tj * b                     # sum d (t - tj) dt
        den = c - 2.0 * tj * e + tj * tj * f  # sum (t - tj)^2 dt
        # onsets at least min_duration_s old: a ramp fitted to a few samples is noise
        ok = (den > 1e-9) & (-tj >= self.min_duration_s)
        if not ok.any():
            return GlrState(0.0, 0.0, 0.0, 0.0)
        lam = np.where(ok, num * num / np.where(ok, den, 1.0), 0.0) / (sigma * sigma)
        j = int(np.argmax(lam))
        slope = num[j] / den[j] if ok[j] else 0.0
        return GlrState(float(lam[j]), float(slope), float(slope * -tj[j]), float(tj[j]))
