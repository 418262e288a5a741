"""One test per defect of the public C++ port listed at the end of vsqp_model.md."""

from __future__ import annotations

import math

import numpy as np
from flightgen import constant_wind_flight

from synthair_companion.core import samples as S
from synthair_companion.core.ekf import AirDataEkf, Noise, rotation_integrals
from synthair_companion.core.frames import dcm_body_to_ned
from synthair_companion.core.pipeline import Pipeline
from synthair_companion.models import ModelInputs, build_force_model
from synthair_companion.settings.profile import load_profile

VSQP = load_profile("vsqp")
MODEL = build_force_model(VSQP.model, VSQP.vehicle.mass_kg)


def _ekf():
    n = VSQP.noise
    return AirDataEkf(Noise(np.array(n.q_accel), np.array(n.q_gyro), np.zeros(3),
                            np.array(n.r_gnss), np.array(n.r_accel_model), None, 25.0))


def test_prediction_keeps_the_prior_covariance():
    """Defect: P was zeroed before the prediction. Here P+ = Phi P Phi^T + Q exactly."""
    ekf = _ekf()
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6))
    ekf.P = a @ a.T + np.eye(6)
    prior = ekf.P.copy()
    ekf.x[:] = (0.0, 0.0, 0.0, 1.0, 2.0, 0.0)  # zero velocity: gyro noise adds nothing
    gyro = (0.2, -0.1, 0.3)
    ekf.predict(0.04, np.array((0.0, 0.0, -9.8)), gyro, np.eye(3))
    phi, _ = rotation_integrals(gyro, 0.04)
    f = np.eye(6)
    f[:3, :3] = phi
    q = np.zeros((6, 6))
    q[:3, :3] = np.diag(VSQP.noise.q_accel)  # dt * 25 Hz = 1 at 0.04 s
    np.testing.assert_allclose(ekf.P, f @ prior @ f.T + q, atol=1e-12)


def test_filter_time_step_is_the_sample_interval():
    """Defect: dt = 0.01 s while running at 25 Hz. Steps carry the real interval, and a
    constant specific force integrates over it."""
    samples, _ = constant_wind_flight(duration_s=5, imu_hz=25.0, turn_amp=0.0)
    pipe = Pipeline(load_profile("kinematic"))
    dts = [r.dt_s for s in samples if (r := pipe.feed(s)) is not None]
    assert np.allclose(dts, 0.04, atol=1e-9)
    ekf = _ekf()
    ekf.x[:] = 0.0
    ekf.predict(0.04, np.array((1.0, 0.0, -9.80665)), (0.0, 0.0, 0.0), np.eye(3))
    assert math.isclose(ekf.x[0], 0.04, rel_tol=1e-12)


def test_angle_of_attack_reaches_the_force_model():
    """Defect: alpha fed to the model was always 0. The wing force changes with w at a
    fixed airspeed."""
    inputs = ModelInputs(pusher_rpm=6000, hover_rpm=0, skew_rad=math.pi / 2)
    va = 20.0
    forces = []
    for alpha in (-0.05, 0.0, 0.05, 0.1):
        f, _ = MODEL.specific_force((va * math.cos(alpha), 0.0, va * math.sin(alpha)), inputs)
        forces.append(f[2])
    assert len({round(x, 6) for x in forces}) == 4
    assert forces[3] < forces[0]  # more lift (more negative z force) at higher alpha


def test_wing_z_force_is_nonzero_and_matches_its_jacobian():
    """Defect: a shadowed variable made the wing z-force 0 while its Jacobian was not.
    The wing alone (the VSQP's coefficients) at 80 deg of skew."""
    from synthair_companion.models.force_model import N_PARAMS, specific_force

    w = MODEL.wing
    prm = np.zeros(N_PARAMS)
    prm[0], prm[1], prm[16] = MODEL.mass_kg, math.radians(15), 1.0
    prm[17:21], prm[21:25], prm[25] = w.kx, w.kz, w.ky
    out = np.empty(12)

    def fz(vel):
        specific_force(prm, *vel, 0.0, 0.0, math.radians(80), out)
        return out[2] * MODEL.mass_kg

    vel = (20.0, 0.5, 1.0)
    f = fz(vel)
    j = out[9:12] * MODEL.mass_kg
    assert abs(f) > 10.0  # lift of a 6.5 kg vehicle at 20 m/s
    h = 1e-6
    for i in range(3):
        d = list(vel)
        d[i] += h
        fp = fz(d)
        d[i] -= 2 * h
        fm = fz(d)
        assert math.isclose(j[i], (fp - fm) / (2 * h), rel_tol=1e-5, abs_tol=1e-7)


def test_az_model_and_its_jacobian_use_the_same_terms():
    """Defect: the a_z model used the y offset while its Jacobian used z. Our a_z has no
    offsets; its prediction and Jacobian agree by finite differences at every state."""
    rng = np.random.default_rng(2)
    for _ in range(30):
        vel = np.array((rng.uniform(5, 25), rng.uniform(-3, 3), rng.uniform(-2, 2)))
        inputs = ModelInputs(rng.uniform(600, 8000), rng.uniform(3000, 4500),
                             rng.uniform(0.2, 1.5))
        f, j = MODEL.specific_force(tuple(vel), inputs)
        for i in range(3):
            d = np.zeros(3)
            d[i] = 1e-6
            fd = (MODEL.specific_force(tuple(vel + d), inputs)[0][2]
                  - MODEL.specific_force(tuple(vel - d), inputs)[0][2]) / 2e-6
            assert math.isclose(j[2, i], fd, rel_tol=1e-5, abs_tol=1e-8)


def test_pitot_never_enters_the_filter():
    """Defect: a disabled pitot stayed in the gain and covariance update. The pitot is
    not a measurement at all: any pitot stream leaves the estimate bit-identical."""
    samples, _ = constant_wind_flight(duration_s=20)
    runs = []
    for pitot in (None, 0.0, 55.0):
        pipe = Pipeline(load_profile("kinematic"))
        out = []
        for s in samples:
            if pitot is not None and isinstance(s, S.ImuSample):
                pipe.feed(S.PitotSample(s.t_s, s.rx_s, pitot, pitot, "test"))
            r = pipe.feed(s)
            if r is not None:
                out.append((r.airspeed_mps, *r.wind_ned_mps, r.airspeed_sigma_mps))
        runs.append(np.array(out))
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])


def test_pusher_rpm_reaches_the_filter():
    """Defect: the pusher RPM never reached the filter. The a_x model (Eq. 13 thrust)
    pulls the estimate: the same flight with another RPM gives another airspeed."""
    samples, _ = constant_wind_flight(duration_s=6)
    innov = {}
    for rpm in (0.0, 7000.0):
        pipe = Pipeline(VSQP)
        vals = []
        for s in samples:
            if isinstance(s, S.ImuSample):
                pipe.feed(S.RpmSample(s.t_s, s.rx_s, "pusher", rpm))
                pipe.feed(S.RpmSample(s.t_s, s.rx_s, "hover", 0.0))
                pipe.feed(S.SkewSample(s.t_s, s.rx_s, math.pi / 2))
            r = pipe.feed(s)
            if r is not None and "accel_x" in r.used:
                vals.append(r.airspeed_mps)
        innov[rpm] = np.array(vals)
    assert len(innov[0.0]) > 50
    assert abs(np.mean(innov[0.0]) - np.mean(innov[7000.0])) > 1.0


def test_quick_convergence_raises_wind_process_noise():
    """Defect: the quick-convergence gain shrank wind Q (x0.01). Ours multiplies it by
    100 during the first 20 s."""
    ekf = _ekf()
    ekf.noise = Noise(ekf.noise.q_accel, ekf.noise.q_gyro, np.array((1.25e-4, 1.25e-4, 1.25e-5)),
                      ekf.noise.r_gnss, ekf.noise.r_accel_model, None, 25.0)
    grow = []
    for gain in (1.0, VSQP.filter.quick_convergence_gain):
        ekf.P = np.eye(6)
        ekf.predict(0.04, np.zeros(3), (0.0, 0.0, 0.0), np.eye(3), gain)
        grow.append(ekf.P[3, 3] - 1.0)
    assert math.isclose(grow[1] / grow[0], 100.0, rel_tol=1e-9)
    samples, _ = constant_wind_flight(duration_s=30)
    pipe = Pipeline(VSQP)
    conv = [r.converging for s in samples if (r := pipe.feed(s)) is not None]
    assert conv[0] and not conv[-1]


def test_update_is_joseph_form_and_symmetric():
    """Defect: plain (I - KH)P update without symmetrisation. Ours equals the Joseph form
    and is exactly symmetric even with a badly conditioned update."""
    rng = np.random.default_rng(5)
    ekf = _ekf()
    a = rng.normal(size=(6, 6))
    ekf.P = a @ a.T + 1e-3 * np.eye(6)
    p0 = ekf.P.copy()
    h = rng.normal(size=(4, 6))
    r = np.array((4e-5, 1e-4, 1e-2, 1.0))
    ekf.update(h, rng.normal(size=4), r)
    s = h @ p0 @ h.T + np.diag(r)
    k = p0 @ h.T @ np.linalg.inv(s)
    ia = np.eye(6) - k @ h
    joseph = ia @ p0 @ ia.T + k @ np.diag(r) @ k.T
    np.testing.assert_allclose(ekf.P, joseph, rtol=1e-9, atol=1e-12)
    assert np.array_equal(ekf.P, ekf.P.T)


def test_gnss_outlier_is_gated_not_fused():
    """A GNSS fix far outside its innovation covariance is reported but not fused."""
    samples, _ = constant_wind_flight(duration_s=15)
    pipe = Pipeline(load_profile("kinematic"))
    gated = []
    for s in samples:
        if isinstance(s, S.VelocitySample) and 10.0 < s.t_s - samples[0].t_s < 10.3:
            s = S.VelocitySample(s.t_s, s.rx_s, (0.0, 0.0, 0.0))
        r = pipe.feed(s)
        if r is not None and r.gnss_gated:
            gated.append(r)
    assert gated and all(abs(r.airspeed_mps - 20.0) < 0.5 for r in gated)
    assert dcm_body_to_ned(0, 0, 0).shape == (3, 3)
