"""Two-sided CUSUM (Page 1954) for a slow drift of the pitot residual.

    d   = r - b                      b: long-term baseline (the estimator's bias)
    g+ <- max(0, g+ + ( d/sigma - k) dt)
    g- <- max(0, g- + (-d/sigma - k) dt)          fire when max(g+, g-) >= h

(g- alone when only a pitot reading low is tested: r = pitot - synthetic < 0.)

sigma = sqrt(sigma_synthetic^2 + noise^2) [m/s]; k [sigma]; h [sigma s]. Weighting by
dt makes h independent of the sample rate, and reads sigma^2 as the residual's variance
per second: the noise is the larger of the healthy residual's RMS and its long-run
sigma (pitot.PitotMonitor._lr_sigma), so a residual correlated over tens of seconds
(gusts) does not accumulate like a drift. The baseline follows r with time constant
``baseline_tau_s`` only while both sums are below h/4, so a drift is not learnt away;
over its first tau seconds it is the running mean.
"""

from __future__ import annotations


class Cusum:
    __slots__ = ("k", "h", "tau", "two_sided", "baseline", "g_pos", "g_neg", "_t", "_learnt")

    def __init__(self, k_sigma: float, threshold: float, baseline_tau_s: float,
                 two_sided: bool = True):
        self.k, self.h, self.tau = k_sigma, threshold, baseline_tau_s
        self.two_sided = two_sided
        self.reset()

    def reset(self) -> None:
        self.baseline: float | None = None
        self.g_pos = self.g_neg = 0.0
        self._t: float | None = None
        self._learnt = 0.0

    @property
    def statistic(self) -> float:
        return max(self.g_pos, self.g_neg)

    def update(self, t_s: float, residual: float, sigma: float, learn: bool) -> float:
        if self.baseline is None:
            self.baseline, self._t = residual, t_s
            return 0.0
        dt = t_s - self._t
        self._t = t_s
        if not 0.0 < dt < 1.0:
            return self.statistic
        z = (residual - self.baseline) / sigma
        if self.two_sided:
            self.g_pos = max(0.0, self.g_pos + (z - self.k) * dt)
        self.g_neg = max(0.0, self.g_neg + (-z - self.k) * dt)
        if learn and self.statistic < self.h / 4:
            # a running mean over the first tau seconds, then an EMA with time constant tau
            self._learnt += dt
            self.baseline += dt / min(self._learnt, self.tau) * (residual - self.baseline)
        return self.statistic
