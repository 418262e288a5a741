"""A failed accelerometer axis, named by the GNSS (paper Table 4 for "each
accelerometer axis").

Between two fixes the GNSS velocity change and the integrated specific force must agree
whatever the air does (kinematics only, no model):

    e_k = (V_k - V_{k-1}) - sum (R_Eb a + g) dt         (gnss_isolation.GnssIsolation.fix)

A biased or stuck accelerometer axis leaves a steady e along that body axis. Over a
window of fixes the unexplained acceleration in the body frame is

    d_b = R_Eb^T (sum e_k) / (sum dt_k)                  [m/s^2, FRD]

and an axis whose |d_b,i| stays at or above its threshold for ``time_s`` is named. The
threshold of each axis grows with its own quiet noise (the GNSS vertical velocity is
noisier than the horizontal one: an ArduPilot SITL plane has an RMS of 0.4-0.5 m/s^2 on z
against 0.05-0.1 on x and y) up to a ceiling:

    thr_i = min(ceiling, max(floor, gain * rms_i)),   rms_i learnt while |d_b,i| < thr_i / 2,

and the ceiling until the axis has learnt for ``warmup_s`` (the SITL plane's z reached
2.6 m/s^2 in its first 10 s of verdicts, before its RMS was known).

Why the GNSS and not the model-axis innovation: the force model's filter absorbs a 2 m/s^2
a_x bias into the drag through its gust states faster than the 0.1 Hz innovation test
passes 1.25 m/s^2 (docs/fault-detection.md), and blames the pitot. The GNSS cannot be
absorbed: it is not the filter's to move.

A window with a gap between fixes longer than ``max_gap_s``, shorter than 80 % of
``window_s``, or with fewer than ``min_rate_hz`` accelerometer samples per second gives
no verdict (a choppy telemetry link integrates a sampled accelerometer over a step of
a quarter second or more). Pure code: fed by the runner at each fix.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

from synthair_companion.monitors.config import ImuGnssSection
from synthair_companion.monitors.criteria import Persistence

#: Time constant of each axis' quiet noise [s]
_RMS_TAU_S = 30.0


class ImuGnssConsistency:
    """The body-frame acceleration the IMU leaves unexplained by the GNSS, per axis."""

    def __init__(self, cfg: ImuGnssSection):
        self.cfg = cfg
        self._win: deque[tuple[float, float, float, float, float, int]] = deque()
        #: per axis: quiet mean square [m^2/s^4] and the time it has learnt [s]
        self._ms = [0.0, 0.0, 0.0]
        self._n = [0.0, 0.0, 0.0]
        self._high = [Persistence(cfg.time_s) for _ in range(3)]
        self._ok = [Persistence(cfg.recovery_s) for _ in range(3)]
        #: the last window's body-frame unexplained acceleration [m/s^2], or None
        self.body_mps2: tuple[float, float, float] | None = None

    def reset(self) -> None:
        """Forget the window (a GNSS fault, the filter restarted); the noise is kept."""
        self._win.clear()
        self.body_mps2 = None
        for p in (*self._high, *self._ok):
            p.reset()

    def threshold(self, axis: int) -> float:
        c = self.cfg
        if self._n[axis] < c.warmup_s:
            return c.ceiling_mps2
        return min(c.ceiling_mps2, max(c.floor_mps2, c.gain * math.sqrt(self._ms[axis])))

    def fix(self, t_s: float, dt_s: float, unexplained_ned_mps: Sequence[float],
            rotation: Sequence[Sequence[float]], imu_samples: int = 1_000_000,
            ) -> tuple[list[bool], list[bool]]:
        """One fix: its interval ``dt_s`` [s], its unexplained velocity change (NED)
        [m/s], the body-to-NED rotation R_Eb now and the accelerometer samples
        integrated since the last fix. Returns, per axis, whether it is
        failed (above its threshold for time_s) and whether it is healthy (below half
        its threshold for recovery_s); both False without a verdict."""
        c = self.cfg
        win = self._win
        e0, e1, e2 = unexplained_ned_mps
        if not (0.0 < dt_s <= c.max_gap_s and math.isfinite(e0) and math.isfinite(e1)
                and math.isfinite(e2)):
            self.reset()
            return [False] * 3, [False] * 3
        win.append((t_s, dt_s, e0, e1, e2, imu_samples))
        while win and win[0][0] <= t_s - c.window_s:
            win.popleft()
        span = sum(w[1] for w in win)
        if span < 0.8 * c.window_s or sum(w[5] for w in win) < c.min_rate_hz * span:
            self.body_mps2 = None
            return [False] * 3, [False] * 3
        s0 = sum(w[2] for w in win) / span
        s1 = sum(w[3] for w in win) / span
        s2 = sum(w[4] for w in win) / span
        # d_b = R_Eb^T d_NED
        d = tuple(rotation[0][i] * s0 + rotation[1][i] * s1 + rotation[2][i] * s2
                  for i in range(3))
        self.body_mps2 = d
        failed, healthy = [False] * 3, [False] * 3
        for i in range(3):
            thr = self.threshold(i)
            x = abs(d[i])
            if x < 0.5 * thr:
                self._n[i] += dt_s
                self._ms[i] += dt_s / min(self._n[i], _RMS_TAU_S) * (d[i] * d[i] - self._ms[i])
            failed[i] = self._high[i].update(t_s, x >= thr)
            healthy[i] = self._ok[i].update(t_s, x < 0.5 * thr)
        return failed, healthy
