"""Simulator (issue 4): stream validity, truth consistency, determinism, faults."""

from __future__ import annotations

import csv
import hashlib
import math
import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from synthair_companion.core.frames import dcm_body_to_ned, euler_rates  # noqa: E402
from synthair_companion.mavlink.decode import Decoder  # noqa: E402
from synthair_companion.mavlink.dialect import mavlink  # noqa: E402
from synthair_companion.mavlink.tlog import TlogStats, iter_tlog  # noqa: E402
from synthair_companion.models import ModelInputs, build_force_model  # noqa: E402
from synthair_companion.settings.profile import load_profile  # noqa: E402
from synthair_companion.sim import (  # noqa: E402
    RECORD_COLUMNS,
    SCENARIOS,
    TRUTH_COLUMNS,
    SimConfig,
    Simulation,
    record_array,
    simulate_to_files,
)
from synthair_companion.sim.vehicles import ForceParams, nominal_profile  # noqa: E402

C = {n: i for i, n in enumerate(RECORD_COLUMNS)}
G0 = 9.80665


def _run(tmp_path, scenario, name="f", **kw):
    tlog, truth = tmp_path / f"{name}.tlog", tmp_path / f"{name}.csv"
    summary = simulate_to_files(SimConfig(scenario, **kw), tlog, truth)
    return tlog, truth, summary


def _truth(path):
    with open(path) as fh:
        header = fh.readline().strip().split(",")
        rows = [line.rstrip("\n").split(",") for line in fh]
    return header, rows


def _messages(tlog, *types):
    out = []
    for rec in iter_tlog(tlog):
        if rec.msg.get_type() in types:
            out.append((rec.rx_s, rec.msg))
    return out


@pytest.fixture(scope="module")
def transition_files(tmp_path_factory):
    """A 140 s vsqp-transition (hover, transition, forward) flown once: the simulation
    with its full-rate record, and the tlog and truth CSV it wrote (``record=True``
    only keeps the physics steps; the files are byte for byte those of the same
    SimConfig without it)."""
    tmp = tmp_path_factory.mktemp("transition")
    tlog, truth = tmp / "t.tlog", tmp / "t.csv"
    sim = Simulation(SimConfig("vsqp-transition", seed=3, duration_s=140.0, record=True))
    simulate_to_files(sim.cfg, tlog, truth, sim=sim)
    return sim, record_array(sim), tlog, truth


@pytest.fixture(scope="module")
def transition_record(transition_files):
    """The simulation and its full-rate record."""
    return transition_files[:2]


# --------------------------------------------------------------------------- stream
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_every_scenario_parses_without_crc_errors(tmp_path, scenario):
    tlog, truth, summary = _run(tmp_path, scenario, duration_s=40.0, seed=2)
    stats = TlogStats()
    n = sum(1 for _ in iter_tlog(tlog, stats))
    assert n == summary.frames > 0
    assert stats.bad_frames == 0 and stats.resyncs == 0 and stats.skipped_bytes == 0
    # pymavlink's own tlog reader agrees: no bad data, no receive errors.
    conn = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega", robust_parsing=True)
    count, bad, last_t = 0, 0, -1.0
    while True:
        m = conn.recv_match()
        if m is None:
            break
        if m.get_type() == "BAD_DATA":
            bad += 1
            continue
        count += 1
        assert m.get_srcSystem() == 1 and m.get_srcComponent() == 1
        assert m._timestamp >= last_t
        last_t = m._timestamp
    assert bad == 0 and conn.mav.total_receive_errors == 0
    assert count == summary.frames
    # The ArduPilot message set at its rates (counts over 40 s of flight).
    by = stats.by_type
    for name, hz in (("HIGHRES_IMU", 50), ("ATTITUDE", 50), ("SCALED_PRESSURE", 20),
                     ("GLOBAL_POSITION_INT", 10), ("GPS_RAW_INT", 10), ("VFR_HUD", 10),
                     ("AIRSPEED", 10), ("ESC_TELEMETRY_1_TO_4", 10), ("SERVO_OUTPUT_RAW", 10),
                     ("EXTENDED_SYS_STATE", 2), ("HEARTBEAT", 1)):
        assert abs(by[name] - 40 * hz) <= 0.05 * 40 * hz + 1, (name, by[name])
    hb = next(m for _, m in _messages(tlog, "HEARTBEAT"))
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    if scenario.startswith("vsqp"):
        assert by["NAMED_VALUE_FLOAT"] >= 390 and by["ESC_TELEMETRY_5_TO_8"] >= 390
    # Truth CSV: exactly the columns, one row per 20 ms.
    header, rows = _truth(truth)
    assert tuple(header) == TRUTH_COLUMNS
    assert len(rows) == summary.truth_rows == 2001
    assert {r[9] for r in rows} <= {"hover", "transition", "forward"}


def test_stream_decodes_into_the_vsqp_inputs(transition_files):
    """What the estimator's decoder makes of the stream matches the simulator's truth:
    skew (NAMED_VALUE_FLOAT SKEW, deg), pusher/hover RPM (ESC 5 / ESC 1-4), pitot
    (press_diff hPa with ArduPilot's ratio), GNSS velocity (cm/s), landed state."""
    sim, rec, tlog, _ = transition_files
    dec = Decoder(load_profile("vsqp").inputs)
    from synthair_companion.core import samples as S

    got: dict[type, list] = {}
    for r in iter_tlog(tlog, wanted_ids=Decoder.WANTED):
        for s in dec.decode(r.msg, r.rx_s):
            got.setdefault(type(s), []).append(s)
    t_rec = rec[:, C["t"]] + sim.cfg.t0_epoch
    skew = [(s.t_s, s.skew_rad) for s in got[S.SkewSample]]
    err = [abs(k - np.interp(t, t_rec, rec[:, C["skew"]])) for t, k in skew]
    assert max(err) < math.radians(1.5)
    assert max(k for _, k in skew) > math.radians(85)  # the transition happened
    pusher = [s for s in got[S.RpmSample] if s.group == "pusher"]
    hover = [s for s in got[S.RpmSample] if s.group == "hover"]
    assert max(s.rpm for s in pusher) > 6000 and max(s.rpm for s in hover) > 3500
    e_p = [abs(s.rpm - np.interp(s.t_s, t_rec, rec[:, C["prop_rpm"]])) for s in pusher]
    assert np.median(e_p) < 60.0
    vel = got[S.VelocitySample]
    assert vel[0].source == "GLOBAL_POSITION_INT"
    vn = np.array([s.vel_ned_mps[0] for s in vel if s.source == "GLOBAL_POSITION_INT"])
    tn = np.array([s.t_s for s in vel if s.source == "GLOBAL_POSITION_INT"])
    assert np.sqrt(np.mean((vn - np.interp(tn, t_rec, rec[:, C["vn"]])) ** 2)) < 0.15
    # Pitot: in forward flight the decoded TAS follows the instantaneous airspeed.
    pit = [s for s in got[S.PitotSample] if s.source == "SCALED_PRESSURE"]
    fwd = [(s.t_s, s.tas_mps) for s in pit
           if np.interp(s.t_s, t_rec, rec[:, C["skew"]]) > math.radians(89)]
    assert len(fwd) > 100
    inst = np.interp([t for t, _ in fwd], t_rec, rec[:, C["tas_inst"]])
    assert abs(np.mean(np.array([v for _, v in fwd]) - inst)) < 0.3
    landed = got[S.LandedSample]
    assert landed[0].on_ground and any(not s.on_ground for s in landed)


# --------------------------------------------------------------------------- truth
def test_truth_airspeed_is_ground_velocity_minus_wind(tmp_path, transition_files):
    """|v_ground - wind| = tas_true_mps to 1e-6 m/s, for the default truth (total wind:
    steady + turbulence, the true airspeed) and for the mean-wind convention."""
    sim, rec, _, default_truth = transition_files
    v = rec[:, [C["vn"], C["ve"], C["vd"]]]
    wm = rec[:, [C["wmn"], C["wme"], C["wmd"]]]
    wt = wm + rec[:, [C["wtn"], C["wte"], C["wtd"]]]
    assert np.max(np.abs(np.linalg.norm(v - wm, axis=1) - rec[:, C["tas_true"]])) < 1e-6
    assert np.max(np.abs(np.linalg.norm(v - wt, axis=1) - rec[:, C["tas_inst"]])) < 1e-6
    every = sim.truth_every
    assert SimConfig("vsqp-transition").truth_wind == "total"  # the fixture's truth CSV
    for conv, ref in (("total", C["tas_inst"]), ("mean", C["tas_true"])):
        if conv == "total":
            truth = default_truth
        else:
            _, truth, _ = _run(tmp_path, "vsqp-transition", conv, seed=3, duration_s=140.0,
                               truth_wind=conv)
        header, rows = _truth(truth)
        arr = np.array([[float(r[i]) for i in (1, 3, 4, 5)] for r in rows])
        # The CSV's own wind gives its airspeed (values written with 6 decimals) ...
        recomputed = np.linalg.norm(v[::every] - arr[:, 1:4], axis=1)
        assert np.max(np.abs(recomputed - arr[:, 0])) < 1e-5
        # ... and both are the simulator's truth at that instant.
        assert np.max(np.abs(arr[:, 0] - rec[::every, ref])) < 1e-6
        w_ref = wt if conv == "total" else wm
        assert np.max(np.abs(arr[:, 1:4] - w_ref[::every])) < 1e-6
    # Turbulence is really there: the two conventions differ by gusts of m/s.
    gust = rec[:, C["tas_inst"]] - rec[:, C["tas_true"]]
    assert 0.5 < np.std(gust) < 4.0
    # EAS = TAS / EAS2TAS at the flight altitude (150 m home: EAS slightly lower).
    eas = np.array([float(r[2]) for r in rows])
    air = np.array([r[10] == "1" for r in rows])
    assert np.all(eas[air] < arr[air, 0]) and np.all(eas[air] > 0.97 * arr[air, 0])
    # Flight phases of the paper (Table 6) all occur, in the air.
    ph = {r[9] for r, a in zip(rows, air, strict=True) if a}
    assert ph == {"hover", "transition", "forward"}


def test_specific_force_is_consistent_with_the_trajectory(transition_record):
    """R_Eb a_imu + g = dv/dt exactly (the velocity is the integral of the specific
    force), and the gyro's body rates integrate to the attitude."""
    sim, rec = transition_record
    dt = sim.dt
    n = len(rec) - 1
    dv = np.diff(rec[:, [C["vn"], C["ve"], C["vd"]]], axis=0) / dt
    worst = 0.0
    for k in range(0, n, 7):
        r = dcm_body_to_ned(rec[k, C["roll"]], rec[k, C["pitch"]], rec[k, C["yaw"]])
        a = r @ rec[k, [C["ax"], C["ay"], C["az"]]] + np.array((0.0, 0.0, G0))
        worst = max(worst, float(np.max(np.abs(a - dv[k]))))
    assert worst < 1e-9
    # Positions: trapezoidal integral of the velocity.
    dp = np.diff(rec[:, [C["pn"], C["pe"], C["pd"]]], axis=0)
    vm = 0.5 * (rec[1:, [C["vn"], C["ve"], C["vd"]]] + rec[:-1, [C["vn"], C["ve"], C["vd"]]])
    air = rec[:-1, C["on_ground"]] < 0.5
    assert np.max(np.abs(dp[air] - vm[air] * dt)) < 1e-9
    # Gyro: Euler-angle kinematics of the body rates reproduce the attitude steps.
    errs = []
    for k in range(0, n, 7):
        er = euler_rates(rec[k, C["roll"]], rec[k, C["pitch"]],
                         tuple(rec[k, [C["p"], C["q"], C["r"]]]))
        d = rec[k + 1, [C["roll"], C["pitch"], C["yaw"]]] - rec[k, [C["roll"], C["pitch"],
                                                                      C["yaw"]]]
        d[2] = (d[2] + math.pi) % (2 * math.pi) - math.pi
        errs.append(np.max(np.abs(np.array(er) * dt - d)))
    assert max(errs) < 1e-9
    # In the air the vehicle really manoeuvres (the test is not vacuous).
    assert np.max(np.abs(dv[air])) > 2.0


def test_stream_specific_force_matches_gnss_velocity_derivative(tmp_path):
    """The noisy stream is consistent too: 1 s means of R_Eb a_imu + g (HIGHRES_IMU,
    ATTITUDE) equal the GLOBAL_POSITION_INT velocity change over the same second."""
    tlog, _, _ = _run(tmp_path, "fixedwing-loiter", seed=4, duration_s=120.0)
    imu = [(t, np.array((m.xacc, m.yacc, m.zacc))) for t, m in _messages(tlog, "HIGHRES_IMU")]
    att = {round(t, 3): (m.roll, m.pitch, m.yaw) for t, m in _messages(tlog, "ATTITUDE")}
    gpi = [(t, np.array((m.vx, m.vy, m.vz)) / 100.0)
           for t, m in _messages(tlog, "GLOBAL_POSITION_INT")]
    acc_t = np.array([t for t, _ in imu])
    acc_ned = np.array([dcm_body_to_ned(*att[round(t, 3)]) @ a + (0.0, 0.0, G0)
                        for t, a in imu])
    gt = np.array([t for t, _ in gpi])
    gv = np.array([v for _, v in gpi])
    errs = []
    for t0 in np.arange(gt[0] + 50.0, gt[-1] - 2.0, 1.0):
        sel = (acc_t >= t0) & (acc_t < t0 + 1.0)
        va = np.array([np.interp(t0, gt, gv[:, i]) for i in range(3)])
        vb = np.array([np.interp(t0 + 1.0, gt, gv[:, i]) for i in range(3)])
        errs.append(acc_ned[sel].mean(axis=0) - (vb - va))
    errs = np.array(errs)
    assert np.sqrt(np.mean(errs**2)) < 0.3
    assert np.max(np.abs(gv[:, :2])) > 15.0


def test_truth_model_is_the_profile_model_without_perturbation():
    """With perturbation 0 the simulator's force evaluation is the estimator's
    ForceModel exactly; with the default it is not (and stays within +-15 %)."""
    prof = nominal_profile("vsqp")
    fm = build_force_model(prof.model, prof.vehicle.mass_kg)
    fp = ForceParams.from_model(prof.model)
    rng = np.random.default_rng(0)
    for _ in range(200):
        u, v, w = rng.uniform(-5, 25), rng.uniform(-4, 4), rng.uniform(-3, 4)
        pr, hr, sk = rng.uniform(0, 9000), rng.uniform(0, 5000), rng.uniform(0, math.pi / 2)
        a, _ = fm.specific_force((u, v, w), ModelInputs(pr, hr, sk))
        f = np.array(fp.model_force(u, v, w, pr, hr, sk)) / prof.vehicle.mass_kg
        assert np.allclose(a, f, rtol=1e-12, atol=1e-12)
    s0 = Simulation(SimConfig("vsqp-transition", seed=5, perturbation=0.0))
    assert s0.truth == s0.nominal
    s1 = Simulation(SimConfig("vsqp-transition", seed=5))
    t, n = s1.truth, s1.nominal
    ratios = [t.fus_kx / n.fus_kx, t.hov_kz / n.hov_kz, t.prop_k1 / n.prop_k1,
              *(a / b for a, b in zip(t.wing_kz[:3], n.wing_kz[:3], strict=True))]
    assert all(0.85 <= r <= 1.15 for r in ratios) and any(abs(r - 1) > 0.01 for r in ratios)


def test_perturbing_by_term_scales_each_force_term_by_one_factor():
    """``perturb_by="term"``: the truth's pusher thrust is the nominal one times a
    single factor at every RPM and airspeed (by coefficient it is not: there the
    cruise thrust, a difference of large terms, can be off by more than the fraction),
    and every term's factor stays within +-15 %."""
    by_term = Simulation(SimConfig("vsqp-transition", seed=5, perturb_by="term"))
    by_coef = Simulation(SimConfig("vsqp-transition", seed=5))

    def thrust(p, rpm, u):
        return p.prop_k1 * rpm * rpm + p.prop_k2 * rpm * u + p.prop_k3 * u

    for sim, single in ((by_term, True), (by_coef, False)):
        t, n = sim.truth, sim.nominal
        ratios = [thrust(t, rpm, u) / thrust(n, rpm, u)
                  for rpm, u in ((4000.0, 6.0), (9500.0, 16.5), (11000.0, 22.0))]
        assert (np.ptp(ratios) < 1e-12) == single, ratios
    t, n = by_term.truth, by_term.nominal
    wing_x = [a / b for a, b in zip(t.wing_kx[:3], n.wing_kx[:3], strict=True)]
    assert np.ptp(wing_x) < 1e-12 and 0.85 <= wing_x[0] <= 1.15
    assert t.hov_kx / n.hov_kx == pytest.approx(t.hov_ky / n.hov_ky, rel=1e-12)
    assert all(0.85 <= r <= 1.15 for r in (t.fus_kx / n.fus_kx, t.hov_kz / n.hov_kz,
                                            thrust(t, 9500.0, 16.5) / thrust(n, 9500.0, 16.5)))
    with pytest.raises(ValueError, match="perturb by"):
        Simulation(SimConfig("vsqp-transition", seed=5, perturb_by="axis"))


# --------------------------------------------------------------------------- determinism
def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_deterministic_by_seed(tmp_path):
    a = _run(tmp_path, "vsqp-skewed", "a", seed=11, duration_s=30.0)
    b = _run(tmp_path, "vsqp-skewed", "b", seed=11, duration_s=30.0)
    c = _run(tmp_path, "vsqp-skewed", "c", seed=12, duration_s=30.0)
    assert _digest(a[0]) == _digest(b[0]) and _digest(a[1]) == _digest(b[1])
    assert _digest(a[0]) != _digest(c[0]) and _digest(a[1]) != _digest(c[1])


def test_duration_is_respected(tmp_path):
    for d in (12.0, 75.0):
        _, truth, s = _run(tmp_path, "quadplane-mission", f"q{d:g}", duration_s=d)
        _, rows = _truth(truth)
        assert float(rows[-1][0]) - float(rows[0][0]) == pytest.approx(d, abs=0.021)


# --------------------------------------------------------------------------- faults
def _pitot_stream(tlog):
    sp = [(t, m.press_diff * 100.0) for t, m in _messages(tlog, "SCALED_PRESSURE")]
    asp = [(t, m.airspeed) for t, m in _messages(tlog, "AIRSPEED")]
    return sp, asp


def test_pitot_faults_in_truth_and_stream(tmp_path):
    healthy, _, _ = _run(tmp_path, "vsqp-transition", "h", seed=6, duration_s=60.0)
    drop, drop_truth, _ = _run(tmp_path, "vsqp-transition", "d", seed=6, duration_s=60.0,
                               faults=["pitot-drop@30"])
    ramp, _, _ = _run(tmp_path, "vsqp-transition", "r", seed=6, duration_s=60.0,
                      faults=["pitot-ramp@30:2.5"])
    t0 = 1_800_000_000.0
    _, rows = _truth(drop_truth)
    for r in rows:
        assert r[11] == ("1" if float(r[0]) - t0 >= 30.0 else "0")
        assert r[12] == r[13] == "0"
    sp_h, as_h = _pitot_stream(healthy)
    sp_d, as_d = _pitot_stream(drop)
    _, as_r = _pitot_stream(ramp)
    for (t, dp_h), (_, dp_d) in zip(sp_h, sp_d, strict=True):
        if t - t0 < 29.95:
            assert dp_d == dp_h
        elif t - t0 >= 30.0:
            assert dp_d == 0.0
    after = [(t, h, r) for (t, h), (_, r) in zip(as_h, as_r, strict=True) if t - t0 >= 30.2]
    assert after
    for t, h, r in after:
        # The ramp acts on the 20 Hz pitot sample that AIRSPEED reports.
        assert r == pytest.approx(max(h + 2.5 * (t - t0 - 30.0), 0.0), abs=2.5 * 0.06)
    # Other streams are untouched by a pitot fault (same seed, same noise).
    imu_h = [m.get_msgbuf() for _, m in _messages(healthy, "HIGHRES_IMU", "ATTITUDE")]
    imu_r = [m.get_msgbuf() for _, m in _messages(ramp, "HIGHRES_IMU", "ATTITUDE")]
    assert len(imu_h) == len(imu_r)
    # HIGHRES_IMU carries diff_pressure, so only ATTITUDE must be byte-identical.
    att_h = [m.get_msgbuf() for _, m in _messages(healthy, "ATTITUDE")]
    att_r = [m.get_msgbuf() for _, m in _messages(ramp, "ATTITUDE")]
    assert att_h == att_r


def test_gnss_rpm_and_skew_faults_in_truth_and_stream(tmp_path):
    tlog, truth, _ = _run(tmp_path, "vsqp-transition", seed=7, duration_s=70.0,
                          faults=["gnss-loss@20:5", "rpm-zero@40", "skew-stuck@30",
                                  "gnss-zero@55/3"])
    t0 = 1_800_000_000.0
    _, rows = _truth(truth)
    for r in rows:
        t = float(r[0]) - t0
        assert r[12] == ("1" if 20.0 <= t < 25.0 or 55.0 <= t < 58.0 else "0")
        assert r[13] == ("1" if t >= 40.0 else "0")
        assert r[11] == "0"
    gpi = [t - t0 for t, _ in _messages(tlog, "GLOBAL_POSITION_INT")]
    assert not any(20.05 < t < 24.95 for t in gpi) and any(25.0 <= t < 26.0 for t in gpi)
    raw = [(t - t0, m) for t, m in _messages(tlog, "GPS_RAW_INT")]
    assert all(m.fix_type < 3 for t, m in raw if 20.3 < t < 24.9)
    assert all(m.fix_type == 3 for t, m in raw if 27.0 < t < 54.0)
    zero = [m for t, m in _messages(tlog, "GLOBAL_POSITION_INT") if 55.05 < t - t0 < 57.9]
    assert zero and all(m.vx == m.vy == m.vz == 0 for m in zero)
    esc = [(t - t0, m.rpm[0]) for t, m in _messages(tlog, "ESC_TELEMETRY_5_TO_8")]
    assert all(r == 0 for t, r in esc if t >= 40.0)
    assert any(r > 3000 for t, r in esc if 30.0 < t < 40.0)  # the pusher was running
    skew_msg = [(t - t0, m.value) for t, m in _messages(tlog, "NAMED_VALUE_FLOAT")]
    stuck = {round(v, 6) for t, v in skew_msg if t >= 30.0}
    assert len(stuck) == 1
    true_skew = [float(r[8]) for r in rows if float(r[0]) - t0 >= 30.0]
    assert max(true_skew) - min(true_skew) > 45.0  # the real wing kept moving


def test_bad_fault_spec_is_a_usage_error(tmp_path):
    from synthair_companion.cli import main

    assert main(["sim", "vsqp-transition", "--out", str(tmp_path / "x.tlog"),
                 "--fault", "pitot-ramp@10"]) == 2
    assert main(["sim", "no-such", "--out", str(tmp_path / "x.tlog")]) == 2
    assert main(["sim", "vsqp-transition"]) == 2
    assert main(["sim", "vsqp-transition", "--out", str(tmp_path / "ok.tlog"), "--duration",
                 "5", "--quiet"]) == 0
    assert (tmp_path / "ok.tlog").stat().st_size > 10_000



def test_airframe_seed_is_one_airframe_flown_twice():
    """``airframe_seed`` draws the truth's coefficients alone: airframe N flown with any
    flight seed has seed N's coefficients, and the flight seed still sets the flight
    (its turbulence differs from another flight seed's)."""
    own = Simulation(SimConfig("vsqp-transition", seed=3))
    again = Simulation(SimConfig("vsqp-transition", seed=8, airframe_seed=3))
    assert again.truth_model_section == own.truth_model_section
    assert again.truth != Simulation(SimConfig("vsqp-transition", seed=8)).truth
    gusts = []
    for seed in (8, 9):
        s = Simulation(SimConfig("vsqp-transition", seed=seed, airframe_seed=3, record=True))
        steps = s.steps()
        for _ in range(500):
            next(steps)
        gusts.append([r[19:22] for r in s.record])  # the turbulence (wtn, wte, wtd)
    assert gusts[0] != gusts[1]


def test_wind_change_turns_the_steady_wind_over_its_slew(tmp_path):
    """``wind_change``: the truth's mean wind is the scenario's before T, the new one
    from T + WIND_CHANGE_S on, and in between on the straight line between the two;
    the CLI refuses a malformed change with exit 2."""
    from synthair_companion.cli import main
    from synthair_companion.sim.config import WIND_CHANGE_S

    cfg = SimConfig("vsqp-hover-wind", seed=2, duration_s=60.0, wind_mps=8.0,
                    wind_from_deg=0.0, turbulence="none", truth_wind="mean",
                    wind_change=(20.0, 4.0, 90.0))
    simulate_to_files(cfg, tmp_path / "w.tlog", tmp_path / "w.csv")
    rows = list(csv.DictReader(open(tmp_path / "w.csv")))
    t0 = float(rows[0]["t_s"])

    def wind_at(t: float) -> tuple[float, float]:
        r = min(rows, key=lambda r: abs(float(r["t_s"]) - t0 - t))
        return float(r["wind_n_mps"]), float(r["wind_e_mps"])

    # from the north (blowing south) at 8, then from the east (blowing west) at 4; the
    # shear scales both by the same factor at one height, so compare directions and
    # the ratio of the speeds
    n0, e0 = wind_at(15.0)
    n1, e1 = wind_at(20.0 + WIND_CHANGE_S + 5.0)
    nm, em = wind_at(20.0 + WIND_CHANGE_S / 2)
    assert n0 < -5.0 and abs(e0) < 1e-6
    assert e1 < -2.0 and abs(n1) < 1e-6
    assert math.hypot(n0, e0) / math.hypot(n1, e1) == pytest.approx(2.0, rel=0.15)
    assert nm == pytest.approx(n0 / 2, rel=0.2) and em == pytest.approx(e1 / 2, rel=0.2)
    for bad in ("20:4", "x:4:90", "-1:4:90"):
        assert main(["sim", "vsqp-hover-wind", "--out", str(tmp_path / "b.tlog"),
                     f"--wind-change={bad}", "--quiet"]) == 2
