"""A failed model input's stand-in fitted on its command (monitors/substitute.py)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from synthair_companion.monitors.config import SubstituteSection
from synthair_companion.monitors.substitute import PUSHER, SKEW, CommandFit, CommandFits
from synthair_companion.settings.profile import load_profile

CFG = SubstituteSection()
RANGE = 10000.0  # the pusher command's map: 0-10000 RPM


def _parts(name):
    prof = load_profile(name)
    return prof.inputs, prof.model


def _feed(fit, t, x, y):
    for ti, xi, yi in zip(t, x, y, strict=True):
        fit.update(ti, xi, yi)


def test_the_fit_finds_the_line_through_a_moving_command():
    """RPM = 1200 + 0.8 x with 60 RPM of noise and a throttle moving over a tenth of
    its range: the slope the data's, pulled toward the profile's 1 by the prior as
    (b C_xx + lambda) / (C_xx + lambda); the reading predicted within 40 RPM wherever
    the command went; the residual the noise."""
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 120.0, 0.04)
    x = 7000.0 + 500.0 * np.sin(2 * np.pi * t / 15.0)
    y = 1200.0 + 0.8 * x + rng.normal(0.0, 60.0, t.size)
    fit = CommandFit(CFG, RANGE)
    _feed(fit, t, x, y)
    a, b = fit.coefficients
    cxx, lam = 500.0**2 / 2, (CFG.prior_spread_fraction * RANGE) ** 2
    assert b == pytest.approx((0.8 * cxx + lam) / (cxx + lam), abs=0.02)
    for xq in (6500.0, 7000.0, 7500.0):
        assert a + b * xq == pytest.approx(1200.0 + 0.8 * xq, abs=40.0)
    assert fit.residual_rms == pytest.approx(60.0, rel=0.15)
    assert fit.usable()


def test_a_command_that_never_moved_keeps_the_profiles_slope_and_learns_the_offset():
    t = np.arange(0.0, 60.0, 0.04)
    x = np.full(t.size, 6000.0)
    y = np.full(t.size, 7000.0)
    fit = CommandFit(CFG, RANGE)
    _feed(fit, t, x, y)
    a, b = fit.coefficients
    assert b == pytest.approx(1.0)
    assert a + b * 6000.0 == pytest.approx(7000.0)
    # near the point it learnt, the prediction moves with the profile's map
    assert a + b * 6200.0 == pytest.approx(7200.0)


def test_not_usable_before_min_fit_s_nor_when_the_line_does_not_explain_the_reading():
    t = np.arange(0.0, CFG.min_fit_s - 1.0, 0.04)
    fit = CommandFit(CFG, RANGE)
    _feed(fit, t, np.full(t.size, 5000.0), np.full(t.size, 5000.0))
    assert not fit.usable()
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 60.0, 0.04)
    noisy = CommandFit(CFG, RANGE)  # 10 % of the range of scatter about the line
    _feed(noisy, t, np.full(t.size, 5000.0), 5000.0 + rng.normal(0.0, 1000.0, t.size))
    assert noisy.fitted_s >= CFG.min_fit_s and not noisy.usable()


def test_the_fit_forgets_over_tau_and_restarts_after_a_long_gap():
    fit = CommandFit(CFG, RANGE)
    t = np.arange(0.0, 60.0, 0.04)
    _feed(fit, t, np.full(t.size, 5000.0), np.full(t.size, 5000.0))
    t2 = np.arange(60.0, 60.0 + 4 * CFG.tau_s, 0.04)
    _feed(fit, t2, np.full(t2.size, 5000.0), np.full(t2.size, 5500.0))
    a, b = fit.coefficients
    assert a + b * 5000.0 == pytest.approx(5500.0, abs=0.05 * 500.0)
    fit.update(t2[-1] + 2 * CFG.tau_s, 5000.0, 4000.0)  # after a gap: a new fit
    assert fit.fitted_s == 0.0 and not fit.usable()


FORWARD_SKEW_RAD = math.radians(90.0)


def _inputs(pusher_rpm, cmd):
    return SimpleNamespace(pusher_rpm=pusher_rpm, hover_rpm=0.0, skew_rad=FORWARD_SKEW_RAD,
                           commands=(cmd, 0.0, FORWARD_SKEW_RAD))


def test_a_failing_sensor_is_not_learnt_once_the_fit_stands():
    """Once usable, a reading that disagrees with the fit (an RPM halved before the
    monitor names it) leaves the fit as it was; the fit says it disagrees."""
    fits = CommandFits(CFG, *_parts("vsqp"), 5.0, 5.0)
    t = np.arange(0.0, 60.0, 0.04)
    for ti in t:
        c = 7000.0 + 300.0 * math.sin(ti / 3.0)
        fits.update(ti, _inputs(1000.0 + c, c), (False, False, False))
    before = fits.fits[PUSHER].coefficients
    assert fits.usable(PUSHER) is not None
    assert fits.agrees(PUSHER, _inputs(8000.0, 7000.0))
    for ti in np.arange(60.0, 70.0, 0.04):
        fits.update(ti, _inputs(4000.0, 7000.0), (False, False, False))
    assert fits.fits[PUSHER].coefficients == before
    assert not fits.agrees(PUSHER, _inputs(4000.0, 7000.0))


def test_a_motor_commanded_off_agrees_only_when_it_reads_below_idle():
    fits = CommandFits(CFG, *_parts("vsqp"), 5.0, 5.0)
    assert fits.agrees(PUSHER, _inputs(0.0, 0.0))
    assert not fits.agrees(PUSHER, _inputs(6000.0, 0.0))


def test_no_fit_where_the_profile_gives_no_command_or_the_filter_no_model():
    fits = CommandFits(CFG, *_parts("fixedwing"), 5.0, 5.0)
    assert fits.fits == [None, None, None]
    assert fits.usable(SKEW) is None
    kinematic = CommandFits(CFG, load_profile("vsqp").inputs, None, 5.0, 5.0)
    assert kinematic.fits == [None, None, None]


def _learnt_fits():
    """Fits that learnt RPM = 1000 + command over 60 s of a throttle moving 300 RPM."""
    fits = CommandFits(CFG, *_parts("vsqp"), 5.0, 5.0)
    for ti in np.arange(0.0, 60.0, 0.04):
        c = 7000.0 + 300.0 * math.sin(ti / 3.0)
        fits.update(ti, _inputs(1000.0 + c, c), (False, False, False))
    return fits


def _named_after(fits, t0, reading, command):
    """Seconds from ``t0`` until ``mismatch`` names the pusher (None: never in 5 s)."""
    for ti in np.arange(t0, t0 + 5.0, 0.04):
        x = command(ti)
        if fits.mismatch(PUSHER, ti, _inputs(reading(ti, x), x)):
            return ti - t0
    return None


def test_a_reading_off_its_settled_command_is_named_after_mismatch_s():
    fits = _learnt_fits()
    after = _named_after(fits, 60.0, lambda t, x: 0.5 * (1000.0 + x), lambda t: 7000.0)
    # the command settled for settle_s, then off for mismatch_s
    assert after == pytest.approx(CFG.settle_s + CFG.mismatch_s, abs=0.1)
    assert fits.holding(PUSHER)


def test_a_healthy_reading_is_never_named():
    rng = np.random.default_rng(3)
    fits = _learnt_fits()
    assert _named_after(fits, 60.0, lambda t, x: 1000.0 + x + rng.normal(0.0, 40.0),
                        lambda t: 7000.0 + 300.0 * math.sin(t / 3.0)) is None


def test_a_moving_command_judges_against_its_last_settle_s():
    """A throttle in turbulence moves by more than the tolerance every few tenths of a
    second: a healthy motor lagging it by 0.3 s is never named, a sensor at 0 is."""
    def command(t):
        return 7000.0 + 300.0 * math.sin(4.0 * t)  # 1200 RPM/s at its fastest

    assert _named_after(_learnt_fits(), 60.0,
                        lambda t, x: 1000.0 + command(t - 0.3), command) is None
    after = _named_after(_learnt_fits(), 60.0, lambda t, x: 0.0, command)
    assert after == pytest.approx(CFG.settle_s + CFG.mismatch_s, abs=0.1)


def test_no_verdict_outside_what_the_fit_has_seen():
    fits = _learnt_fits()
    # a throttle slewing 2000 RPM/s across 5000-9000: mostly beyond the commands seen
    assert _named_after(fits, 60.0, lambda t, x: 500.0,
                        lambda t: 5000.0 + 2000.0 * ((t - 60.0) % 2.0)) is None
    # full throttle, far above the 6700-7300 the fit learnt: no extrapolated verdict
    assert _named_after(_learnt_fits(), 60.0, lambda t, x: 0.5 * x, lambda t: 10000.0) is None


def _explained(accel_from_rpm):
    """``MonitoredPipeline._explain`` over one step of a VSQP at 20 m/s in still air,
    its pusher command fitted as RPM = command, the command 8000 and the reading 0,
    the accelerometer reading what the force model gives for ``accel_from_rpm``:
    (squared residual with the reading, with the command)."""
    from synthair_companion.core import samples as S
    from synthair_companion.models.force_model import ModelInputs
    from synthair_companion.monitors.runner import MonitoredPipeline

    mp = MonitoredPipeline(load_profile("vsqp"))
    for ti in np.arange(0.0, 30.0, 0.04):
        c = 8000.0 + 300.0 * math.sin(ti)
        mp.fits.fits[PUSHER].update(ti, c, c)
    mp.vote.wind_ned_mps, mp.vote.agreed_t = (0.0, 0.0, 0.0), 30.0
    mp._last_vel = S.VelocitySample(30.0, 30.0, (20.0, 0.0, 0.0))
    f, _ = mp.pipeline.model.specific_force((20.0, 0.0, 0.0),
                                            ModelInputs(accel_from_rpm, 0.0, math.pi / 2))
    inp = SimpleNamespace(pusher_rpm=0.0, hover_rpm=0.0, skew_rad=math.pi / 2,
                          commands=(8000.0, 0.0, math.pi / 2), attitude=(0.0, 0.0, 0.0),
                          accel=tuple(f))
    ss = [0.0, 0.0]
    mp._explain(PUSHER, SimpleNamespace(t_s=30.0, inputs=inp, vel_body_mps=(5.0, 0.0, 0.0)),
                ss)
    return ss


def test_the_acceleration_says_whether_the_sensor_or_the_motor_failed():
    """An RPM of 0 under a throttle of 8000: if the vehicle accelerates as the thrust of
    8000 RPM makes it, the sensor failed (the command explains it); if it decelerates
    as with no thrust, the motor did, and the sensor is right (the air velocity is the
    held wind's, not the filter's 5 m/s, which the failed input would have dragged)."""
    sensor_failed = _explained(8000.0)
    assert sensor_failed[1] < 1e-9 < sensor_failed[0]
    motor_failed = _explained(0.0)
    assert motor_failed[0] < 1e-9 < motor_failed[1]
