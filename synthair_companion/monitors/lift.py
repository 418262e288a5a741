"""Lift-implied airspeed: a second, gust-aware reference for the pitot monitor.

The synthetic airspeed comes from GNSS and inertia, so it cannot see gusts: a gust
moves the pitot and not the estimate, and the pitot residual carries the along-track
turbulence (on the shared real flight, healthy drops of 3-4 m/s within 1.5 s). The
wing sees the same gust the pitot does. In wing-borne flight the specific force
normal to the wing is the lift over the mass (Wenz & Johansen Eq. 7-8):

    f_z = -V_a^2 (rho S / 2 m) (C_L0 + alpha C_La)                          (Eq. 8)

With theta = (rho S / 2 m) (C_L0, C_La) learnt online by recursive least squares on
y = -f_z / V_pitot^2 = theta . (1, alpha) while the pitot is healthy (the paper
estimates the same two coefficients in its MHE; a forgetting time constant lets them
follow density and configuration), the lift-implied airspeed is

    V_lift = sqrt(-f_z / (theta . (1, alpha)))

and ``gap = V_lift - V_pitot`` stays small through gusts (the lift rises and falls
with V^2) but grows with a pitot that reads low while the wing still flies. Vertical
gusts and vibration make the gap noisy: its healthy RMS is learnt, and the reference
is only offered where that RMS is small (an accelerometer drowned in vibration, such
as the SITL plane's, turns it off: ``max_rms_mps``).

All signals are low-passed (2nd-order Butterworth, ``lowpass_hz``) at the pitot
sample times; alpha is the estimate's angle of attack.
"""

from __future__ import annotations

import math

from synthair_companion.core.butterworth import ScalarButter2

G0 = 9.80665


class LiftReference:
    """``update`` once per pitot sample; ``gap_mps`` then holds V_lift - V_pitot [m/s]
    and ``v_lift_mps`` V_lift [m/s] (both None when there is no lift reference at this
    sample)."""

    def __init__(self, lowpass_hz: float, tau_s: float, min_load_g: float,
                 warmup_s: float, rms_tau_s: float = 60.0):
        self.tau_s = tau_s
        self.min_fz = min_load_g * G0
        self.warmup_s = warmup_s
        self.rms_tau_s = rms_tau_s
        self._lp_fz = ScalarButter2(lowpass_hz)
        self._lp_v = ScalarButter2(lowpass_hz)
        self._lp_a = ScalarButter2(lowpass_hz)
        self._prev_t: float | None = None
        self.reset_fit()
        self.gap_mps: float | None = None
        self.v_lift_mps: float | None = None

    def reset_fit(self) -> None:
        # theta in [1/m]; the prior (about a 0.035 1/m small UAV, zero slope) is weak
        self._th0 = 0.035
        self._th1 = 0.0
        self._p00, self._p01, self._p11 = 1.0, 0.0, 1.0
        self._learnt_s = 0.0
        self._ms = 0.0
        self._ms_n = 0.0

    def update(self, t_s: float, pitot_tas: float, fz_mps2: float, alpha_rad: float,
               wingborne: bool, learn: bool) -> float | None:
        dt = t_s - self._prev_t if self._prev_t is not None else 0.0
        self._prev_t = t_s
        if not 0.0 < dt < 1.0:
            self._lp_fz.reset()
            self._lp_v.reset()
            self._lp_a.reset()
            dt = 0.0
        fz = self._lp_fz(fz_mps2, dt)
        v = self._lp_v(pitot_tas, dt)
        a = self._lp_a(alpha_rad, dt)
        self.gap_mps = None
        self.v_lift_mps = None
        if not wingborne or -fz < self.min_fz or v < 1.0:
            return None
        k = self._th0 + self._th1 * a
        if self._learnt_s >= self.warmup_s / 2 and k > 1e-5:
            self.v_lift_mps = math.sqrt(-fz / k)
            self.gap_mps = self.v_lift_mps - v
        if learn and dt > 0.0:
            self._rls(dt, -fz / (v * v), a)
            if self.gap_mps is not None:
                self._ms_n += dt
                w = dt / min(self._ms_n, self.rms_tau_s)
                self._ms += w * (self.gap_mps * self.gap_mps - self._ms)
        return self.gap_mps

    def _rls(self, dt: float, y: float, a: float) -> None:
        """Exponentially forgetting RLS on y = th0 + th1 a (forgetting exp(-dt/tau))."""
        lam = math.exp(-dt / self.tau_s)
        p00, p01, p11 = self._p00 / lam, self._p01 / lam, self._p11 / lam
        # measurement noise of y relative to its size (the scale of theta)
        r = 1e-6
        ph0 = p00 + p01 * a
        ph1 = p01 + p11 * a
        s = ph0 + ph1 * a + r
        k0, k1 = ph0 / s, ph1 / s
        e = y - (self._th0 + self._th1 * a)
        self._th0 += k0 * e
        self._th1 += k1 * e
        self._p00 = p00 - k0 * ph0
        self._p01 = p01 - k0 * ph1
        self._p11 = p11 - k1 * ph1
        self._learnt_s += dt

    @property
    def gap_rms_mps(self) -> float | None:
        """RMS of the healthy gap [m/s], learnt over the second half of ``warmup_s``
        (the first half fits the coefficients)."""
        return math.sqrt(self._ms) if self._ms_n >= self.warmup_s / 2 else None
