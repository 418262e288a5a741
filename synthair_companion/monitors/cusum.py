"""The ``cusum`` criterion of the pitot monitor: a slow drift (Page 1954, CusumSection).

    d   = r - b                      b: long-term baseline (the estimator's bias)
    g+ <- max(0, g+ + ( d/sigma - k) dt)
    g- <- max(0, g- + (-d/sigma - k) dt)          fire when max(g+, g-) >= h

(g- alone when only a pitot reading low is tested: r = pitot - synthetic < 0.)
sigma = residual.cusum_sigma [m/s] (the residual's noise as it was 30 s ago where
that was lower: a drift does not teach its own sigma); k [sigma]; h [sigma s].
Weighting by dt makes h independent of the sample rate. The baseline follows r with
time constant ``baseline_tau_s`` only while both sums are below h/4, so a drift is
not learnt away; over its first tau seconds it is the running mean. It is the
estimate's bias, and an estimate that converges (its sigma halved: the wind seen in a
turn) has another: the quiet test then restarts (SIGMA_DROP). The caller feeds
the samples with a verdict only: a gap under a second between two is bridged, a longer
one restarts the test (``cusum_update``).

Plain Python on float arrays, compiled with the other pitot units.
"""

from __future__ import annotations

import numpy as np

from synthair_companion.compiled import jit_together
from synthair_companion.monitors.config import CusumSection
from synthair_companion.monitors.criteria import pmax, pmin

# ---------------------------------------------------------------- state layout
(S_BASELINE, S_HAVE_BASELINE, S_G_POS, S_G_NEG, S_T, S_LEARNT, S_STATISTIC,
 S_SIGMA, S_SIGMA_NOW) = range(9)
N_STATE = 9  # S_STATISTIC: max(g+, g-) when the criterion last fired (its event's)
STATE = {"baseline": S_BASELINE, "have_baseline": S_HAVE_BASELINE, "g_pos": S_G_POS,
         "g_neg": S_G_NEG, "t": S_T, "learnt": S_LEARNT, "statistic": S_STATISTIC,
         "sigma": S_SIGMA, "sigma_now": S_SIGMA_NOW}

#: the baseline is the estimate's bias: one learnt while the estimate's own sigma was
#: more than 1/SIGMA_DROP times what it is now is not the bias of the estimate that has
#: since converged, and the quiet test restarts (S_SIGMA: that sigma, learnt alike)
SIGMA_DROP = 0.5
#: S_SIGMA_NOW: the estimate's sigma low-passed over SIGMA_TAU_S [s] (it rises and
#: falls by a factor of ten between two GNSS fixes)
SIGMA_TAU_S = 2.0

# ---------------------------------------------------------------- configuration layout
C_ENABLED, C_K, C_H, C_TAU, C_TWO_SIDED = range(5)
N_CONFIG = 5
CONFIG = {"enabled": C_ENABLED, "k": C_K, "h": C_H, "tau": C_TAU,
          "two_sided": C_TWO_SIDED}


def cusum_config(cfg: CusumSection) -> np.ndarray:
    """The configuration array of ``[monitors.pitot.cusum]``."""
    c = np.zeros(N_CONFIG)
    c[C_ENABLED] = 1.0 if cfg.enabled else 0.0
    c[C_K] = cfg.k_sigma
    c[C_H] = cfg.threshold
    c[C_TAU] = cfg.baseline_tau_s
    c[C_TWO_SIDED] = 1.0 if cfg.direction == "both" else 0.0
    return c


def cusum_state() -> np.ndarray:
    """A fresh state: no baseline, both sums at zero."""
    return np.zeros(N_STATE)


def cusum_reset(s):
    """The CUSUM starts afresh: no baseline, both sums at zero."""
    s[S_HAVE_BASELINE] = 0.0
    s[S_G_POS] = 0.0
    s[S_G_NEG] = 0.0
    s[S_LEARNT] = 0.0


def cusum_statistic(s):
    """max(g+, g-) [sigma s] as it stands."""
    return pmax(s[S_G_POS], s[S_G_NEG])


def cusum_update(s, c, t_s, residual, sigma, sigma_est, learn):
    """One sample of the raw residual: the statistic max(g+, g-) [sigma s]; the
    baseline learns while ``learn`` and both sums are below h/4. ``sigma``: the
    residual's [m/s] (residual.cusum_sigma); ``sigma_est``: the estimate's own. A gap
    under a second since the previous sample is bridged (a one-sample suspension
    between two GNSS fixes: a restart would relearn the baseline as a running mean from
    one sample on, and a drift into it); a gap of a second or more restarts the test
    here, and so does, while it learns and both sums are below h/4, an estimate whose
    sigma has fallen below SIGMA_DROP of the one its baseline was learnt on."""
    if s[S_HAVE_BASELINE] != 0.0 and (
            t_s - s[S_T] >= 1.0
            or (learn and s[S_SIGMA_NOW] < SIGMA_DROP * s[S_SIGMA]
                and pmax(s[S_G_POS], s[S_G_NEG]) < c[C_H] / 4)):
        cusum_reset(s)
    if s[S_HAVE_BASELINE] == 0.0:
        s[S_BASELINE], s[S_HAVE_BASELINE], s[S_T] = residual, 1.0, t_s
        s[S_SIGMA], s[S_SIGMA_NOW] = sigma_est, sigma_est
        return 0.0
    dt = t_s - s[S_T]
    if not dt > 0.0:  # a repeated (or older) time stamp: nothing new
        return cusum_statistic(s)
    s[S_T] = t_s
    s[S_SIGMA_NOW] += pmin(dt / SIGMA_TAU_S, 1.0) * (sigma_est - s[S_SIGMA_NOW])
    z = (residual - s[S_BASELINE]) / sigma
    k = c[C_K]
    if c[C_TWO_SIDED] != 0.0:
        s[S_G_POS] = pmax(0.0, s[S_G_POS] + (z - k) * dt)
    s[S_G_NEG] = pmax(0.0, s[S_G_NEG] + (-z - k) * dt)
    if learn and pmax(s[S_G_POS], s[S_G_NEG]) < c[C_H] / 4:
        s[S_LEARNT] += dt
        w = dt / pmin(s[S_LEARNT], c[C_TAU])
        s[S_BASELINE] += w * (residual - s[S_BASELINE])
        s[S_SIGMA] += w * (sigma_est - s[S_SIGMA])
    return cusum_statistic(s)


def cusum_quiet(c, statistic):
    """Both sums below a quarter of the threshold: the baselines may learn."""
    return statistic < c[C_H] / 4


def cusum_has_baseline(s):
    """A baseline has been set."""
    return s[S_HAVE_BASELINE] != 0.0


def cusum_deviation(s, x):
    """``x`` minus the baseline [m/s] (the caller checks there is one)."""
    return x - s[S_BASELINE]


def cusum_baseline(s):
    """The baseline [m/s], 0.0 while there is none."""
    return s[S_BASELINE] if s[S_HAVE_BASELINE] != 0.0 and s[S_BASELINE] != 0.0 else 0.0


def cusum_hit(s, c, statistic, converging, noise_known):
    """The criterion fires: enabled, the filter not converging quickly, the residual's
    noise learnt, and the statistic at least h (kept for the event)."""
    hit = (c[C_ENABLED] != 0.0 and not converging and noise_known
           and statistic >= c[C_H])
    if hit:
        s[S_STATISTIC] = statistic
    return hit


_JIT = jit_together(globals(), ("cusum_reset", "cusum_statistic", "cusum_update",
                                "cusum_quiet",
                                "cusum_has_baseline", "cusum_deviation", "cusum_baseline",
                                "cusum_hit"))


def cusum_detail(s) -> dict:
    """What a ``cusum`` event reports, from the state of the sample that fired."""
    return {"cusum_statistic": float(s[S_STATISTIC]), "baseline_mps": float(s[S_BASELINE])}


def cusum_restart(s) -> None:
    """A latched fault cleared: the sums restart, the baseline is kept."""
    s[S_G_POS] = s[S_G_NEG] = 0.0


def _optional(st, have: int, at: int) -> float | None:
    return float(st[at]) if st[have] else None


class CusumView:
    """The CUSUM's readings (read-only)."""

    __slots__ = ("_st",)

    def __init__(self, st):
        self._st = st

    @property
    def baseline(self) -> float | None:
        return _optional(self._st, S_HAVE_BASELINE, S_BASELINE)

    @property
    def g_pos(self) -> float:
        return float(self._st[S_G_POS])

    @property
    def g_neg(self) -> float:
        return float(self._st[S_G_NEG])

    @property
    def statistic(self) -> float:
        return max(self.g_pos, self.g_neg)
