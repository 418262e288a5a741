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
sample times; alpha is the estimate's angle of attack. The implementation is the pitot
kernel's (pitot_kernel.py: ``_lift_reference_nb``, ``_rls_nb``, ``_lift_test_nb``).
"""

from __future__ import annotations

G0 = 9.80665


#: The lift fit's prior (theta in 1/m: about a 0.035 1/m small UAV, zero slope; weak,
#: covariance diag(1, 1)) and the time constant of the healthy gap's mean square [s].
PRIOR_TH0 = 0.035
PRIOR_TH1 = 0.0
PRIOR_P = (1.0, 0.0, 1.0)
RMS_TAU_S = 60.0
