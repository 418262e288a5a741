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
the caller's sigma is at least that long-run sigma (pitot_kernel._lr_sigma_nb).

``d`` is the residual minus a slow baseline (the estimator's bias), which is frozen
while the statistic is elevated so a slow fault is not absorbed into it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class GlrState:
    statistic: float
    slope_mps2: float
    error_mps: float
    onset_s: float


def glr_evaluate(t_abs, d, w, min_duration_s, sigma):
    """max over onsets of L(t0), with its slope, error and onset (see the module text):
    (statistic, slope [m/s^2], error now [m/s], onset [s, <= 0]). ``t_abs`` [s], ``d``
    [m/s], ``w`` the sample intervals [s]; the onsets' suffix sums in one backward loop,
    times relative to the last sample (numerical conditioning); only onsets at least
    ``min_duration_s`` old are candidates (a ramp fitted to a few samples is noise)."""
    n = len(t_abs)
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


#: The ramp test's constants (the pitot kernel's GLR, pitot_kernel.py): the residual's
#: slow baseline [s], how often the statistic is evaluated [s] (a ramp test needs no
#: more than 10 Hz, and it keeps the cost per sample small), the youngest candidate
#: onset [s], and the first capacity of the window array [samples].
BASELINE_TAU_S = 10.0
EVAL_PERIOD_S = 0.1
MIN_DURATION_S = 1.2
WINDOW_COLUMNS = 256
