"""The pitot monitor's latch: a detected fault holds until the residual has been
healthy for ``recovery_s`` (PitotSection.recovery_*).

Healthy is judged on the residual's low-pass y (``recovery_lowpass_s``) around the
CUSUM's baseline, restarted at every sample whose residual is beyond the high
threshold so that it holds the healthy readings, not the fault's level (a noisy but
healthy pitot would otherwise restart the period at every excursion). Toward the side
the fault read, |y| must stay below half the residual at detection, at least
``recovery_k_sigma`` healthy RMS (the configured noise floor until that is learnt), at
most the low threshold: a drift is not healthy while it grows, while after a large
drop a gust may move the healthy residual a few m/s that way. Away from it the bound
is the low threshold (the estimator's bias wanders while the baselines are frozen).
The filtered residual itself must also be below the low threshold: a baseline learnt
while the pitot was already wrong (a fault present before the first verdict, a drift)
holds the fault's level, and what ``low`` would call a fault is not healthy. Its rate
must be below the derivative threshold, nothing stuck or suspended, and a fault the
drift criterion latched settled (drift.drift_settled).

Plain Python, compiled with the other pitot units.
"""

from __future__ import annotations

import numpy as np

from synthair_companion.compiled import jit_together
from synthair_companion.monitors.config import PitotSection
from synthair_companion.monitors.criteria import PS_HAVE_SINCE, PS_SIZE, persist_block, pmax, pmin

# ---------------------------------------------------------------- state layout
S_FAULTY = 0  # a fault is latched
S_Y = 1  # the residual's low-pass around the baseline [m/s]
S_HAVE_Y = 2
S_D0 = 3  # the residual around the baseline when the fault was detected [m/s]
P_HEALTHY = 4  # the healthy condition's persistence block
S_SUSPECT = P_HEALTHY + PS_SIZE  # what is latched is a suspect (a warning), not failed
N_STATE = S_SUSPECT + 1
STATE = {"faulty": S_FAULTY, "y": S_Y, "have_y": S_HAVE_Y, "d0": S_D0,
         "healthy": P_HEALTHY, "suspect": S_SUSPECT}
BLOCKS = {P_HEALTHY: PS_SIZE}

# ---------------------------------------------------------------- configuration layout
C_RECOVERY_S, C_LOWPASS_S, C_K_SIGMA, C_NOISE_FLOOR = range(4)
N_CONFIG = 4
CONFIG = {"recovery_s": C_RECOVERY_S, "lowpass_s": C_LOWPASS_S, "k_sigma": C_K_SIGMA,
          "noise_floor": C_NOISE_FLOOR}


def recovery_config(cfg: PitotSection) -> np.ndarray:
    """The configuration array of ``recovery_s``, ``recovery_lowpass_s``,
    ``recovery_k_sigma`` and the noise floor (``glr.noise_mps``)."""
    c = np.zeros(N_CONFIG)
    c[C_RECOVERY_S] = cfg.recovery_s
    c[C_LOWPASS_S] = cfg.recovery_lowpass_s
    c[C_K_SIGMA] = cfg.recovery_k_sigma
    c[C_NOISE_FLOOR] = cfg.glr.noise_mps
    return c


def recovery_state() -> np.ndarray:
    """A fresh state: nothing latched."""
    return np.zeros(N_STATE)


def latched(s):
    """A fault is latched (suspect or failed)."""
    return s[S_FAULTY] != 0.0


def latched_suspect(s):
    """What is latched is a suspect: the failed criteria still judge."""
    return s[S_FAULTY] != 0.0 and s[S_SUSPECT] != 0.0


def recovery_step(s, c, t_s, r, d, dt, dev_rms, noise_known, z_low, z_high, rate_ok,
                  others_ok):
    """One sample of a latched fault: True once it has been healthy for ``recovery_s``.
    ``r``: the filtered residual [m/s]; ``d``: ``r`` minus the CUSUM baseline;
    ``rate_ok``: its rate below the derivative threshold; ``others_ok``: nothing stuck
    or suspended, the drift criterion settled."""
    d0 = s[S_D0]
    side = 1.0 if d0 > 0.0 else -1.0 if d0 < 0.0 else 0.0
    noise = dev_rms if noise_known else c[C_NOISE_FLOOR]
    bound = pmin(z_low, pmax(0.5 * abs(d0), c[C_K_SIGMA] * noise))
    if s[S_HAVE_Y] == 0.0 or not (0.0 < dt and dt < 1.0) or abs(r) >= z_high:
        s[S_Y], s[S_HAVE_Y] = d, 1.0
    else:
        s[S_Y] += pmin(dt / c[C_LOWPASS_S], 1.0) * (d - s[S_Y])
    y = s[S_Y]
    toward = side * y if side != 0.0 else abs(y)
    healthy = (toward < bound and -side * y < z_low and abs(d) < z_high and abs(r) < z_high
               and rate_ok and others_ok)
    return persist_block(s, P_HEALTHY, t_s, healthy, c[C_RECOVERY_S])


_JIT = jit_together(globals(), ("latched", "latched_suspect", "recovery_step"))


def recovery_detect(s, d0: float, suspect: bool = False) -> None:
    """A fault is detected (``suspect``: at the suspect stage; a failed one ends a
    suspect): latched, the healthy period starts afresh."""
    s[S_FAULTY] = 1.0
    s[S_SUSPECT] = 1.0 if suspect else 0.0
    s[P_HEALTHY + PS_HAVE_SINCE] = 0.0
    s[S_HAVE_Y] = 0.0
    s[S_D0] = d0


def recovery_clear(s) -> None:
    """The latched fault cleared."""
    s[S_FAULTY] = 0.0
    s[S_SUSPECT] = 0.0
