"""The lift-implied airspeed reference (monitors/lift.py, Wenz & Johansen Eq. 8)."""

from __future__ import annotations

import math

import numpy as np
from conftest import ALFA, ALFA_ENGINE_FAILURE_S, SITL_PLANE

from synthair_companion.monitors import lift as L
from synthair_companion.monitors.config import LiftSection, PitotSection
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile

K0, K1 = 0.03, 0.9  # rho S / 2m (C_L0, C_La) [1/m]


def _flight(seconds: float, rate_hz: float = 10.0, seed: int = 1):
    """Wing-borne flight: airspeed with gusts, alpha wandering, f_z from Eq. 8."""
    rng = np.random.default_rng(seed)
    n = int(seconds * rate_hz)
    t = np.arange(n) / rate_hz
    gust = np.convolve(rng.normal(0, 1.0, n), np.ones(10) / 10 ** 0.5, mode="same")
    v = 18.0 + 1.5 * np.sin(0.2 * t) + gust
    alpha = 0.04 + 0.02 * np.sin(0.13 * t) + 0.005 * rng.normal(size=n)
    fz = -v * v * (K0 + K1 * alpha)
    return t, v, alpha, fz


class _Lift:
    """The lift unit's reference alone (lift.lift_reference)."""

    def __init__(self, warmup_s: float):
        cfg = PitotSection(lift=LiftSection(lowpass_hz=2.0, tau_s=20.0, min_load_g=0.3,
                                            warmup_s=warmup_s))
        self.cf = L.lift_config(cfg.lift, cfg.low.threshold)
        self.st = L.lift_state()
        self.view = L.LiftView(self.st, self.cf)

    def update(self, t_s, pitot_tas, fz_mps2, alpha_rad, wingborne, learn):
        """V_lift - V_pitot [m/s], or None where there is none at this sample."""
        L.lift_reference(self.st, self.cf, float(t_s), float(pitot_tas), float(fz_mps2),
                         float(alpha_rad), bool(wingborne), bool(learn))
        return self.view.gap_mps

    @property
    def gap_rms_mps(self):
        return self.view.gap_rms_mps


def test_gusts_move_pitot_and_lift_together():
    t, v, alpha, fz = _flight(120.0)
    ref = _Lift(20.0)
    gaps = []
    for ti, vi, ai, fi in zip(t, v, alpha, fz, strict=True):
        g = ref.update(ti, vi, fi, ai, wingborne=True, learn=True)
        if g is not None and ti > 30:
            gaps.append(g)
    gaps = np.array(gaps)
    # the pitot itself swings by several m/s in the gusts; the gap does not
    assert np.ptp(v[t > 30]) > 6.0
    assert np.sqrt(np.mean(gaps**2)) < 0.2 and np.abs(gaps).max() < 0.6
    assert ref.gap_rms_mps is not None and ref.gap_rms_mps < 0.2


def test_a_pitot_reading_low_opens_the_gap():
    t, v, alpha, fz = _flight(120.0)
    ref = _Lift(20.0)
    last = None
    for ti, vi, ai, fi in zip(t, v, alpha, fz, strict=True):
        faulty = ti >= 100.0
        pitot = vi * 0.8 if faulty else vi
        g = ref.update(ti, pitot, fi, ai, wingborne=True, learn=not faulty)
        if ti > 105:
            last = (g, vi)
    g, vi = last
    assert math.isclose(g, 0.2 * vi, rel_tol=0.15)


def test_no_reference_off_the_wing():
    ref = _Lift(0.2)
    for k in range(100):
        assert ref.update(k * 0.1, 15.0, -9.8, 0.05, wingborne=False, learn=True) is None
    # upside-down or unloaded wing: below 0.3 g of lift
    for k in range(100, 200):
        assert ref.update(k * 0.1, 15.0, -1.0, 0.05, wingborne=True, learn=True) is None


def _monitor_after(log, profile, end=None):
    prof = load_profile(profile)
    mp = MonitoredPipeline(prof)
    process_tlog(log, prof, end_s=end, pipeline=mp, keep_results=False)
    return mp.pitot


def test_lift_reference_on_the_real_flight_and_off_on_a_vibrating_imu():
    """The real flight's accelerometer gives a lift reference within 0.8-0.9 m/s RMS;
    the SITL plane's (25 m/s^2 of simulated vibration) does not, and the test stays off
    there instead of firing on vibration."""
    real = _monitor_after(ALFA, "kinematic", ALFA_ENGINE_FAILURE_S).lift.gap_rms_mps
    assert real is not None and real < 1.0
    cfg = load_profile("kinematic")
    sitl = _monitor_after(SITL_PLANE, "kinematic").lift.gap_rms_mps
    assert sitl is not None
    assert sitl > MonitoredPipeline(cfg).cfg.pitot.lift.max_rms_mps
