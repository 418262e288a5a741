"""JSBSim flights (issue 4): an independent physics source through the same sensors,
telemetry and truth as the built-in simulator.

Stream validity (zero CRC errors, ArduPilot's message set at its rates), truth
consistency (|v_ground - wind| = tas_true_mps to 1e-6 m/s, and JSBSim's own vtrue),
specific force consistent with the trajectory, a controlled flight, determinism,
faults, the CLI and live mode, and the kinematic estimator's accuracy with the c172
profile.
"""

from __future__ import annotations

import hashlib
import math
import os
import socket
import threading
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from synthair_companion.core.frames import dcm_body_to_ned  # noqa: E402
from synthair_companion.mavlink.dialect import mavlink, new_parser  # noqa: E402
from synthair_companion.mavlink.tlog import TlogStats, iter_tlog  # noqa: E402
from synthair_companion.offline import process_tlog  # noqa: E402
from synthair_companion.settings.profile import load_profile  # noqa: E402
from synthair_companion.sim import TRUTH_COLUMNS, SimConfig, simulate_to_files  # noqa: E402
from synthair_companion.sim.jsbsim_flight import (  # noqa: E402
    JSBSIM_SCENARIOS,
    RECORD_COLUMNS,
    JsbsimFlight,
    record_array,
)
from synthair_companion.sim.live import LiveStats, run_live  # noqa: E402

C = {n: i for i, n in enumerate(RECORD_COLUMNS)}
G0 = 9.80665
T0 = 1_800_000_000.0
#: Flight lengths [s]: the loiter covers four circles, the straight flight its first
#: 4 km leg and 180 deg turn.
LOITER_S = 180.0
STRAIGHT_S = 120.0


def _truth(path):
    with open(path) as fh:
        header = fh.readline().strip().split(",")
        rows = [line.rstrip("\n").split(",") for line in fh]
    return header, rows


def _fly(tmp_path_factory, scenario: str, duration: float, seed: int = 3, **kw):
    d = tmp_path_factory.mktemp(scenario)
    tlog, truth = d / "f.tlog", d / "f.csv"
    cfg = SimConfig(scenario, seed=seed, duration_s=duration, record=True, **kw)
    flight = JsbsimFlight(cfg)
    summary = simulate_to_files(cfg, tlog, truth, sim=flight)
    return {"tlog": tlog, "truth": truth, "summary": summary, "flight": flight,
            "rec": record_array(flight), "duration": duration}


@pytest.fixture(scope="module")
def loiter(tmp_path_factory):
    """jsbsim-loiter as shipped (8 m/s wind, moderate turbulence), seed 3."""
    return _fly(tmp_path_factory, "jsbsim-loiter", LOITER_S)


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """jsbsim-straight as shipped (8 m/s wind, light turbulence), seed 3."""
    return _fly(tmp_path_factory, "jsbsim-straight", STRAIGHT_S)


@pytest.fixture(params=["loiter", "straight"])
def flight(request):
    return request.getfixturevalue(request.param)


# --------------------------------------------------------------------------- stream
def test_tlog_parses_with_zero_crc_errors(flight):
    tlog, summary, dur = flight["tlog"], flight["summary"], flight["duration"]
    stats = TlogStats()
    n = sum(1 for _ in iter_tlog(tlog, stats))
    assert n == summary.frames > 0
    assert stats.bad_frames == 0 and stats.resyncs == 0 and stats.skipped_bytes == 0
    # pymavlink's own reader agrees: no bad data, no receive errors, ids 1/1, time order.
    conn = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega", robust_parsing=True)
    count, bad, last_t = 0, 0, -1.0
    while (m := conn.recv_match()) is not None:
        if m.get_type() == "BAD_DATA":
            bad += 1
            continue
        count += 1
        assert m.get_srcSystem() == 1 and m.get_srcComponent() == 1
        assert m._timestamp >= last_t
        last_t = m._timestamp
    assert bad == 0 and conn.mav.total_receive_errors == 0 and count == summary.frames
    # ArduPilot's message set at its rates, as the built-in simulator sends it.
    by = stats.by_type
    for name, hz in (("HIGHRES_IMU", 50), ("ATTITUDE", 50), ("SCALED_PRESSURE", 20),
                     ("GLOBAL_POSITION_INT", 10), ("GPS_RAW_INT", 10), ("VFR_HUD", 10),
                     ("AIRSPEED", 10), ("ESC_TELEMETRY_1_TO_4", 10), ("SERVO_OUTPUT_RAW", 10),
                     ("EXTENDED_SYS_STATE", 2), ("HEARTBEAT", 1), ("SYS_STATUS", 1)):
        assert abs(by[name] - dur * hz) <= 0.05 * dur * hz + 1, (name, by[name])
    assert "ESC_TELEMETRY_5_TO_8" not in by and "NAMED_VALUE_FLOAT" not in by
    hb = next(r.msg for r in iter_tlog(tlog) if r.msg.get_type() == "HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_FIXED_WING
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    # Truth CSV: exactly the columns, 50 Hz, forward flight in the air.
    header, rows = _truth(flight["truth"])
    assert tuple(header) == TRUTH_COLUMNS
    assert len(rows) == summary.truth_rows == int(round(dur * 50)) + 1
    assert {(r[8], r[9], r[10], r[11], r[12], r[13]) for r in rows} == {
        ("90.000", "forward", "1", "0", "0", "0")}


def test_stream_carries_the_jsbsim_state(loiter):
    """HIGHRES_IMU, ATTITUDE, GLOBAL_POSITION_INT, SCALED_PRESSURE/AIRSPEED and the
    baro follow the record (sensor noise and the pitot convention only)."""
    rec = loiter["rec"]
    t_rec = rec[:, C["t"]] + T0
    att, gpi, sp, asp, hi = [], [], [], [], []
    for r in iter_tlog(loiter["tlog"]):
        m, ty = r.msg, r.msg.get_type()
        if ty == "ATTITUDE":
            att.append((r.rx_s, m.roll, m.pitch))
        elif ty == "GLOBAL_POSITION_INT":
            gpi.append((r.rx_s, m.vx / 100.0, m.relative_alt / 1000.0))
        elif ty == "SCALED_PRESSURE":
            sp.append((r.rx_s, m.press_abs * 100.0, m.press_diff * 100.0))
        elif ty == "AIRSPEED":
            asp.append((r.rx_s, m.airspeed))
        elif ty == "HIGHRES_IMU":
            hi.append((r.rx_s, m.zacc, m.xgyro))
    att, gpi, sp, asp, hi = (np.array(x) for x in (att, gpi, sp, asp, hi))
    roll = np.interp(att[:, 0], t_rec, rec[:, C["roll"]])
    assert np.sqrt(np.mean((att[:, 1] - roll) ** 2)) < math.radians(0.6)  # AHRS error
    assert np.degrees(np.median(att[:, 1])) == pytest.approx(30.0, abs=3.0)  # banked
    vn = np.interp(gpi[:, 0], t_rec, rec[:, C["vn"]])
    assert np.sqrt(np.mean((gpi[:, 1] - vn) ** 2)) < 0.15
    assert np.max(np.abs(gpi[:, 2] - np.interp(gpi[:, 0], t_rec, -rec[:, C["pd"]]))) < 0.01
    # Pitot: ArduPilot's dp = EAS^2 / 1.9936 of the instantaneous flow, EAS from
    # JSBSim's density; AIRSPEED reports that EAS.
    eas = np.interp(asp[:, 0], t_rec, rec[:, C["eas"]])
    assert abs(np.mean(asp[:, 1] - eas)) < 0.05 and np.std(asp[:, 1] - eas) < 0.3
    eas_sp = np.sqrt(1.9936 * np.maximum(sp[:, 2], 0.0))
    assert abs(np.mean(eas_sp - np.interp(sp[:, 0], t_rec, rec[:, C["eas"]]))) < 0.15
    # Baro at 250 m above sea level (ISA: 98.36 kPa).
    assert np.median(sp[:, 1]) == pytest.approx(98_362.0, abs=60.0)
    # The IMU: about -g/cos(30 deg) on z in the turn, the true roll rate on x.
    assert np.median(hi[:, 1]) == pytest.approx(-G0 / math.cos(math.radians(30)), abs=0.2)
    p = np.interp(hi[:, 0], t_rec, rec[:, C["p"]])
    assert np.sqrt(np.mean((hi[:, 2] - p) ** 2)) < 0.002


# --------------------------------------------------------------------------- truth
def test_truth_airspeed_is_ground_velocity_minus_wind(flight):
    """|v_ground - wind| = tas_true_mps to 1e-6 m/s (total wind: steady + turbulence),
    and that is JSBSim's own velocities/vtrue-fps; the CSV carries the same numbers."""
    rec = flight["rec"]
    v = rec[:, [C["vn"], C["ve"], C["vd"]]]
    wt = rec[:, [C["wtn"], C["wte"], C["wtd"]]]
    wm = rec[:, [C["wmn"], C["wme"], C["wmd"]]]
    assert np.max(np.abs(np.linalg.norm(v - wt, axis=1) - rec[:, C["tas_true"]])) < 1e-6
    assert np.max(np.abs(rec[:, C["tas_true"]] - rec[:, C["tas_jsbsim"]])) < 1e-6
    assert np.max(np.abs(np.linalg.norm(v - wm, axis=1) - rec[:, C["tas_mean"]])) < 1e-6
    # The body air velocity JSBSim reports is R_Eb^T (v - w) of the same numbers.
    for k in range(0, len(rec), 97):
        r = dcm_body_to_ned(*rec[k, [C["roll"], C["pitch"], C["yaw"]]])
        assert np.allclose(r.T @ (v[k] - wt[k]), rec[k, [C["u"], C["v"], C["w"]]], atol=1e-6)
    _, rows = _truth(flight["truth"])
    arr = np.array([[float(r[i]) for i in (0, 1, 2, 3, 4, 5)] for r in rows])
    assert np.max(np.abs(arr[:, 0] - T0 - rec[:, C["t"]])) < 1e-3
    # The CSV's own wind gives its airspeed (values written with 6 decimals) ...
    assert np.max(np.abs(np.linalg.norm(v - arr[:, 3:6], axis=1) - arr[:, 1])) < 1e-5
    # ... and both are the record's truth.
    assert np.max(np.abs(arr[:, 1] - rec[:, C["tas_true"]])) < 1e-6
    assert np.max(np.abs(arr[:, 3:6] - wt)) < 1e-6
    assert np.max(np.abs(arr[:, 2] - rec[:, C["eas"]])) < 1e-6
    assert np.all(arr[:, 2] < arr[:, 1]) and np.all(arr[:, 2] > 0.97 * arr[:, 1])
    # JSBSim's Dryden turbulence is really there (the straight scenario's is light),
    # on top of the 8 m/s wind at 50 m (10.1 m/s at 250 m with the 1/7 shear law).
    gust = rec[:, C["tas_true"]] - rec[:, C["tas_mean"]]
    light = flight["flight"].turbulence == "light"
    assert (0.3 if light else 0.7) < np.std(gust[len(gust) // 4:]) < (1.2 if light else 2.5)
    assert np.linalg.norm(wm, axis=1) == pytest.approx(8.0 * 5.0 ** (1 / 7), abs=0.05)


def test_mean_wind_truth_convention(tmp_path):
    cfg = SimConfig("jsbsim-loiter", seed=5, duration_s=20.0, truth_wind="mean",
                    record=True)
    fl = JsbsimFlight(cfg)
    simulate_to_files(cfg, None, tmp_path / "m.csv", sim=fl)
    rec = record_array(fl)
    _, rows = _truth(tmp_path / "m.csv")
    arr = np.array([[float(r[i]) for i in (1, 3, 4, 5)] for r in rows])
    assert np.max(np.abs(arr[:, 0] - rec[:, C["tas_mean"]])) < 1e-6
    assert np.max(np.abs(arr[:, 1:] - rec[:, [C["wmn"], C["wme"], C["wmd"]]])) < 1e-6


def test_specific_force_is_consistent_with_the_trajectory(flight):
    """R_Eb f_imu + g = dv/dt over every 20 ms frame. f_imu is the frame's mean
    specific force (forces/fb*-total-lbs / mass) and JSBSim integrates it with
    rectangular Euler, so what is left is the rotating earth JSBSim integrates and
    our g = 9.80665 m/s^2 does not know (Coriolis 2 Omega v = 0.006 m/s^2, WGS84
    gravity at 52 deg N): measured below 0.01 m/s^2, asserted below 0.03 m/s^2."""
    rec = flight["rec"]
    dt = flight["flight"].dt
    v = rec[:, [C["vn"], C["ve"], C["vd"]]]
    dv = np.diff(v, axis=0) / dt
    a = np.array([dcm_body_to_ned(*rec[k, [C["roll"], C["pitch"], C["yaw"]]])
                  @ rec[k, [C["ax"], C["ay"], C["az"]]] for k in range(1, len(rec))])
    a[:, 2] += G0
    err = a - dv
    assert np.max(np.abs(err)) < 0.03
    assert np.max(np.abs(err.mean(axis=0))) < 0.01
    # The record's NED acceleration column is the same quantity.
    assert np.max(np.abs(rec[1:, [C["an"], C["ae"], C["ad"]]] - a)) < 1e-9
    # Not vacuous: the vehicle manoeuvres and gusts shake it by m/s^2.
    assert np.max(np.abs(dv)) > 4.0 and np.std(dv[:, 2]) > 0.3


def test_stream_specific_force_matches_gnss_velocity_derivative(loiter):
    """The noisy stream too: 1 s means of R_Eb a_imu + g (HIGHRES_IMU, ATTITUDE) equal
    the GLOBAL_POSITION_INT velocity change over the same second."""
    imu, att, gpi = [], {}, []
    for r in iter_tlog(loiter["tlog"]):
        m, ty = r.msg, r.msg.get_type()
        if ty == "HIGHRES_IMU":
            imu.append((r.rx_s, (m.xacc, m.yacc, m.zacc)))
        elif ty == "ATTITUDE":
            att[round(r.rx_s, 3)] = (m.roll, m.pitch, m.yaw)
        elif ty == "GLOBAL_POSITION_INT":
            gpi.append((r.rx_s, (m.vx / 100.0, m.vy / 100.0, m.vz / 100.0)))
    acc_t = np.array([t for t, _ in imu])
    acc = np.array([dcm_body_to_ned(*att[round(t, 3)]) @ np.array(a) + (0.0, 0.0, G0)
                    for t, a in imu])
    gt = np.array([t for t, _ in gpi])
    gv = np.array([v for _, v in gpi])
    errs = []
    for t0 in np.arange(gt[0] + 30.0, gt[-1] - 2.0, 1.0):
        sel = (acc_t >= t0) & (acc_t < t0 + 1.0)
        va = np.array([np.interp(t0, gt, gv[:, i]) for i in range(3)])
        vb = np.array([np.interp(t0 + 1.0, gt, gv[:, i]) for i in range(3)])
        errs.append(acc[sel].mean(axis=0) - (vb - va))
    assert np.sqrt(np.mean(np.array(errs) ** 2)) < 0.3
    assert np.max(np.abs(gv[:, :2])) > 40.0


# --------------------------------------------------------------------------- the flight
def test_autopilot_flies_the_plans(loiter, straight):
    """Trimmed start, then the plan: altitude and airspeed held, 30 deg bank circles
    (loiter), straight legs joined by a 180 deg turn (straight)."""
    for f in (loiter, straight):
        rec = f["rec"]
        assert rec[0, C["tas_true"]] == pytest.approx(41.0, abs=1e-6)  # the trim's TAS
        assert abs(rec[1, C["tas_true"]] - 41.0) < 0.3 and abs(rec[1, C["vd"]]) < 0.05
        h = -rec[:, C["pd"]]
        assert np.max(np.abs(h - 250.0)) < 5.0
        assert np.sqrt(np.mean((rec[:, C["tas_mean"]] - 41.0) ** 2)) < 3.0
    rec = loiter["rec"]
    roll = np.degrees(rec[250:, C["roll"]])
    assert np.mean(roll) == pytest.approx(30.0, abs=1.5) and np.min(roll) > 15.0
    yaw = np.unwrap(rec[:, C["yaw"]])
    assert np.degrees(yaw[-1] - yaw[0]) > 4 * 360.0 - 90.0  # four circles in 180 s
    rec = straight["rec"]
    course = np.degrees(np.arctan2(rec[:, C["ve"]], rec[:, C["vn"]])) % 360.0
    t = rec[:, C["t"]]
    first = (t > 10.0) & (t < 60.0)
    assert np.max(np.abs(course[first] - 300.0)) < 4.0  # on the line
    assert np.max(np.abs(np.degrees(rec[first, C["roll"]]))) < 8.0
    assert np.max(np.degrees(rec[:, C["roll"]])) > 25.0  # the turn
    last = t > STRAIGHT_S - 10.0
    assert np.all(np.abs(course[last] - 120.0) < 10.0)  # back along the reversed leg
    # 2 R = 2 V^2 / (g tan 30 deg) = 594 m abeam the outbound line.
    d = np.radians(300.0)
    cross = -rec[:, C["pn"]] * math.sin(d) + rec[:, C["pe"]] * math.cos(d)
    assert cross[-1] == pytest.approx(594.0, abs=30.0)


def test_deterministic_by_seed(tmp_path):
    def run(name, seed):
        tl, tr = tmp_path / f"{name}.tlog", tmp_path / f"{name}.csv"
        simulate_to_files(SimConfig("jsbsim-loiter", seed=seed, duration_s=15.0), tl, tr)
        return (hashlib.sha256(tl.read_bytes()).hexdigest(),
                hashlib.sha256(tr.read_bytes()).hexdigest())

    a, b, c = run("a", 11), run("b", 11), run("c", 12)
    assert a == b
    assert a[0] != c[0] and a[1] != c[1]  # sensor noise and JSBSim's gusts both change


def test_faults_in_truth_and_stream(tmp_path):
    tlog, truth = tmp_path / "f.tlog", tmp_path / "f.csv"
    simulate_to_files(SimConfig("jsbsim-straight", seed=4, duration_s=30.0,
                                faults=["pitot-drop@10", "gnss-loss@15:5", "rpm-zero@25"]),
                      tlog, truth)
    _, rows = _truth(truth)
    for r in rows:
        t = float(r[0]) - T0
        assert r[11] == ("1" if t >= 10.0 else "0")
        assert r[12] == ("1" if 15.0 <= t < 20.0 else "0")
        assert r[13] == ("1" if t >= 25.0 else "0")
    asp, gpi, esc = [], [], []
    for r in iter_tlog(tlog):
        ty, t = r.msg.get_type(), r.rx_s - T0
        if ty == "AIRSPEED":
            asp.append((t, r.msg.airspeed))
        elif ty == "GLOBAL_POSITION_INT":
            gpi.append(t)
        elif ty == "ESC_TELEMETRY_1_TO_4":
            esc.append((t, r.msg.rpm[2]))  # ESC 3: ArduPlane's throttle motor
    assert all(v > 35.0 for t, v in asp if t < 9.9) and all(v == 0.0 for t, v in asp
                                                            if t >= 10.1)
    assert not any(15.05 < t < 19.95 for t in gpi) and any(20.0 <= t < 21.0 for t in gpi)
    assert all(r > 1000 for t, r in esc if t < 24.9) and all(r == 0 for t, r in esc
                                                             if t >= 25.1)


# --------------------------------------------------------------------------- CLI, live
def test_cli_runs_jsbsim_scenarios(tmp_path, capsys):
    from synthair_companion.cli import main

    out, truth = tmp_path / "c.tlog", tmp_path / "c.csv"
    assert main(["sim", "jsbsim-loiter", "--out", str(out), "--truth", str(truth),
                 "--seed", "3", "--duration", "8", "--turbulence", "light",
                 "--wind", "5", "--wind-from", "270"]) == 0
    err = capsys.readouterr().err
    assert "jsbsim-loiter seed 3: 8 s of flight" in err
    _, rows = _truth(truth)
    assert len(rows) == 401
    # 5 m/s from the west at 50 m: the air moves east (JSBSim's NED wind vector).
    w = np.array([[float(r[3]), float(r[4])] for r in rows[:1]])[0]
    assert w[0] == pytest.approx(0.0, abs=0.3) and w[1] == pytest.approx(
        5.0 * 5.0 ** (1 / 7), abs=0.3)
    assert sum(1 for _ in iter_tlog(out)) > 1000
    assert set(JSBSIM_SCENARIOS) == {"jsbsim-loiter", "jsbsim-straight"}
    with pytest.raises(SystemExit):
        main(["sim", "--help"])
    assert "jsbsim-straight" in capsys.readouterr().out
    assert main(["sim", "jsbsim-nope", "--out", str(out)]) == 2


def test_live_mode_streams_a_jsbsim_flight():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    port = sock.getsockname()[1]
    flight = JsbsimFlight(SimConfig("jsbsim-straight", seed=1, duration_s=4.0))
    stats = LiveStats()
    th = threading.Thread(target=run_live, args=(flight, f"udpout:127.0.0.1:{port}", 10.0),
                          kwargs={"stats": stats}, daemon=True)
    th.start()
    parser = new_parser(255, 190)
    msgs = []
    end = time.monotonic() + 5.0
    try:
        while th.is_alive() and time.monotonic() < end:
            try:
                data, _ = sock.recvfrom(65535)
            except TimeoutError:
                continue
            msgs.extend(parser.parse_buffer(data) or [])
    finally:
        th.join(timeout=5.0)
        sock.close()
    assert not th.is_alive()
    types = {m.get_type() for m in msgs}
    assert {"HEARTBEAT", "HIGHRES_IMU", "GLOBAL_POSITION_INT", "AIRSPEED"} <= types
    assert stats.frames_sent == len(msgs) > 500 and stats.sim_time_s == pytest.approx(4.0,
                                                                                      abs=0.05)


# --------------------------------------------------------------------------- estimator
def _kinematic_rms(tlog, truth) -> tuple[float, int]:
    """RMS of the kinematic estimator's valid airborne airspeed against
    tas_true_mps (matched by time, as tools/sim_accuracy.py)."""
    _, rows = _truth(truth)
    t_truth = np.array([float(r[0]) for r in rows])
    tas_truth = np.array([float(r[1]) for r in rows])
    run = process_tlog(tlog, load_profile("c172"), "kinematic")
    assert run.tlog.bad_frames == 0
    rx = np.array([r.rx_s for r in run.results])
    est = np.array([r.airspeed_mps for r in run.results])
    valid = np.array([r.valid for r in run.results], dtype=bool)
    err = est[valid] - np.interp(rx[valid], t_truth, tas_truth)
    return float(np.sqrt(np.mean(err**2))), int(valid.sum())


def test_kinematic_estimator_on_jsbsim_loiter(loiter, tmp_path):
    """The kinematic estimator (c172 profile) against the truth of an independent
    physics source.

    Moderate turbulence, truth = total wind (the gusts, sigma_u ~ 1.5 m/s at 250 m,
    which a wind estimator cannot follow): measured 1.45 m/s RMS on this flight
    (seed 3, 180 s; seeds 1-6: 1.44-2.25 m/s), bound 1.5 x 1.45 = 2.2 m/s.

    Calm air (no turbulence, the same wind), which leaves only the sensors, the
    estimator and the time base: measured 0.26 m/s RMS (seed 3, 120 s), bound
    1.5 x 0.26 = 0.4 m/s.
    """
    rms, n = _kinematic_rms(loiter["tlog"], loiter["truth"])
    assert n > 0.8 * LOITER_S * 25  # valid almost from the start: the circles excite it
    assert rms <= 2.2, rms
    tlog, truth = tmp_path / "calm.tlog", tmp_path / "calm.csv"
    simulate_to_files(SimConfig("jsbsim-loiter", seed=3, duration_s=120.0,
                                turbulence="none"), tlog, truth)
    rms_calm, n = _kinematic_rms(tlog, truth)
    assert n > 2000
    assert rms_calm <= 0.4, rms_calm
    assert rms_calm < 0.5 * rms  # the gusts, not the simulator, dominate the first number
