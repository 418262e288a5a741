"""Numerical health of the filter: SPD covariance, no NaN ever, exact prefilter."""

from __future__ import annotations

import math

import numpy as np
from conftest import assert_stays_spd
from flightgen import constant_wind_flight
from scipy.signal import butter

from synthair_companion.core import samples as S
from synthair_companion.core.butterworth import butter2_coefficients
from synthair_companion.core.ekf import AirDataEkf, Noise
from synthair_companion.core.pipeline import Pipeline
from synthair_companion.settings.profile import load_profile


def _noise(profile="vsqp"):
    n = load_profile(profile).noise
    return Noise(np.array(n.q_accel), np.array(n.q_gyro), np.array(n.q_wind),
                 np.array(n.r_gnss), np.array(n.r_accel_model), None, 25.0)


def test_covariance_stays_symmetric_positive_definite_over_1e5_random_steps():
    rng = np.random.default_rng(1)
    ekf = AirDataEkf(_noise())
    ekf.initialise(np.array((15.0, 0.0, 1.0)), 1.0, np.array((25.0, 25.0, 1.0)))
    assert assert_stays_spd(ekf, rng, 100_000, check_last=100) > 0


def test_butterworth_matches_scipy():
    for fc, fs in ((5, 25), (4, 10), (0.1, 25), (1, 50)):
        b, a = butter2_coefficients(fc, fs)
        bs, as_ = butter(2, fc, fs=fs)
        np.testing.assert_allclose(b, bs, rtol=1e-12)
        np.testing.assert_allclose(a, as_, rtol=1e-12)


def test_nan_and_garbage_never_reach_the_state():
    prof = load_profile("kinematic")
    pipe = Pipeline(prof)
    samples, _ = constant_wind_flight(duration_s=30)
    rng = np.random.default_rng(3)
    bad_values = (math.nan, math.inf, -math.inf, 1e308, -1e308)
    n_results = 0
    for i, s in enumerate(samples):
        if i % 7 == 3 and isinstance(s, S.ImuSample | S.VelocitySample | S.AttitudeSample):
            x = rng.choice(bad_values)
            if isinstance(s, S.ImuSample):
                s = S.ImuSample(s.t_s, s.rx_s, (x, 0.0, -9.8), s.gyro_frd_radps)
            elif isinstance(s, S.VelocitySample):
                s = S.VelocitySample(s.t_s, s.rx_s, (x, x, 0.0))
            else:
                s = S.AttitudeSample(s.t_s, s.rx_s, x, 0.0, 0.0)
        res = pipe.feed(s)
        if res is not None:
            n_results += 1
            assert math.isfinite(res.airspeed_mps) and math.isfinite(res.airspeed_sigma_mps)
            assert all(math.isfinite(v) for v in res.wind_ned_mps)
            assert pipe.ekf.is_finite()
    assert n_results > 100  # it kept estimating through the garbage


def test_decoder_rejects_nonfinite_fields():
    from synthair_companion.mavlink.decode import Decoder
    from synthair_companion.mavlink.dialect import mavlink

    d = Decoder(load_profile("kinematic").inputs)
    hb = mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)
    mav = mavlink.MAVLink(None, 1, 1)
    for m in (hb,):
        m.pack(mav)
        d.decode(m, 0.0)
    msgs = [
        mavlink.MAVLink_attitude_message(1000, math.nan, 0, 0, 0, 0, 0),
        mavlink.MAVLink_highres_imu_message(1_000_000, math.nan, 0, -9.8, 0, 0, 0, 0, 0, 0,
                                            1000, 0, 0, 20, 0),
        mavlink.MAVLink_scaled_pressure_message(1000, 1000.0, math.inf, 2000),
        mavlink.MAVLink_local_position_ned_message(1000, 0, 0, 0, math.nan, 0, 0),
    ]
    for m in msgs:
        m.pack(mav)
        samples = d.decode(m, 1.0)
        assert not any(isinstance(s, S.ImuSample | S.AttitudeSample | S.PitotSample |
                                  S.VelocitySample) for s in samples), m.get_type()
    assert sum(d.stats.rejected.values()) >= 4


def test_constant_wind_flight_with_turns_converges_to_the_true_wind():
    wind = (4.0, -3.0, 0.0)
    samples, truth = constant_wind_flight(duration_s=150, wind=wind)
    pipe = Pipeline(load_profile("kinematic"))
    results = [r for s in samples if (r := pipe.feed(s)) is not None]
    last = [r for r in results if r.t_s > results[-1].t_s - 20]
    est = np.mean([r.wind_ned_mps for r in last], axis=0)
    assert np.linalg.norm(est[:2] - np.array(wind[:2])) < 0.3, est
    assert abs(est[2] - wind[2]) < 0.3
    err = [abs(r.airspeed_mps - 20.0) for r in last]
    assert max(err) < 0.5


def test_constant_wind_with_the_vsqp_force_model_profile_stays_finite():
    samples, _ = constant_wind_flight(duration_s=40, accel_noise=0.05)
    pipe = Pipeline(load_profile("vsqp"))
    for s in samples:
        r = pipe.feed(s)
        if r is not None:
            assert math.isfinite(r.airspeed_mps)
