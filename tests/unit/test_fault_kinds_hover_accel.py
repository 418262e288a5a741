"""The hover-rotor RPM and accelerometer fault kinds (issue 17, paper Table 4):
parsing, laws, the tlog rewriter and the simulator."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest

from synthair_companion.cli import main as cli_main
from synthair_companion.core import samples as S
from synthair_companion.faults import KINDS, FaultInjector, FaultSpec, parse_fault, rewrite_tlog
from synthair_companion.mavlink.decode import ACCEL_UNIT_MPS2, MG_TO_MPS2, Decoder
from synthair_companion.mavlink.dialect import mavlink, new_parser
from synthair_companion.mavlink.tlog import TlogStats, iter_tlog, write_record
from synthair_companion.settings.profile import InputsSection, load_profile
from synthair_companion.sim import SimConfig, simulate_to_files

VSQP = load_profile("vsqp").inputs  # hover ESC 1-4, pusher ESC 5
QUADPLANE = load_profile("quadplane").inputs  # hover from SERVO5-8, pusher ESC 3

NEW_KINDS = ("hover-rpm-zero", "hover-rpm-frozen", "hover-rpm-scaled",
             "accel-x-bias", "accel-y-bias", "accel-z-bias",
             "accel-x-stuck", "accel-y-stuck", "accel-z-stuck")


# ------------------------------------------------------------------ parsing
@pytest.mark.parametrize(
    "text, kind, param, dur, target, axis",
    [
        ("hover-rpm-zero@60", "hover-rpm-zero", None, None, "hover_rpm", None),
        ("hover-rpm-frozen@60/10", "hover-rpm-frozen", None, 10.0, "hover_rpm", None),
        ("HOVER-RPM-SCALED@60:0.5/10", "hover-rpm-scaled", 0.5, 10.0, "hover_rpm", None),
        ("hover-rpm-scaled@60:0", "hover-rpm-scaled", 0.0, None, "hover_rpm", None),
        ("accel-x-bias@60:2/10", "accel-x-bias", 2.0, 10.0, "accel", 0),
        ("accel-y-bias@60:-1.5", "accel-y-bias", -1.5, None, "accel", 1),
        ("accel-z-bias@60:3/10", "accel-z-bias", 3.0, 10.0, "accel", 2),
        ("accel-x-stuck@60", "accel-x-stuck", None, None, "accel", 0),
        ("accel-y-stuck@60/5", "accel-y-stuck", None, 5.0, "accel", 1),
        ("accel-z-stuck@60", "accel-z-stuck", None, None, "accel", 2),
    ],
)
def test_parse_new_kinds(text, kind, param, dur, target, axis):
    f = parse_fault(text)
    assert (f.kind, f.t_start_s, f.param, f.duration_s) == (kind, 60.0, param, dur)
    assert (f.target, f.axis) == (target, axis)
    assert parse_fault(str(f)) == f


def test_every_new_kind_is_listed_with_its_parameter():
    assert set(NEW_KINDS) <= set(KINDS)
    for k in NEW_KINDS:
        assert KINDS[k].param == ("required" if k.endswith(("-scaled", "-bias")) else "none")
    # pusher kinds keep their target
    assert {KINDS[k].target for k in ("rpm-zero", "rpm-frozen", "rpm-scaled")} == {"rpm"}


@pytest.mark.parametrize(
    "text, words",
    [
        ("hover-rpm-scaled@1", "needs :PARAM"),
        ("hover-rpm-scaled@1:1", "not 1"),
        ("hover-rpm-scaled@1:-0.5", ">= 0"),
        ("hover-rpm-zero@1:2", "takes no parameter"),
        ("hover-rpm-frozen@1:2", "takes no parameter"),
        ("accel-x-bias@1", "needs :PARAM"),
        ("accel-y-bias@1:0", "nonzero"),
        ("accel-z-bias@1:200", "16 g"),
        ("accel-z-bias@1:abc", "not a number"),
        ("accel-x-stuck@1:0.5", "takes no parameter"),
        ("accel-w-bias@1:2", "unknown kind"),
        ("accel-bias@1:2", "unknown kind"),
    ],
)
def test_parse_new_kinds_errors(text, words):
    with pytest.raises(ValueError, match=words) as exc:
        parse_fault(text)
    assert repr(text) in str(exc.value)


def test_direct_construction_is_validated():
    with pytest.raises(ValueError, match="needs a parameter"):
        FaultSpec("accel-x-bias", 1.0)
    with pytest.raises(ValueError, match="bias must be nonzero"):
        FaultSpec("accel-x-bias", 1.0, 0.0)
    with pytest.raises(ValueError, match="16 g"):
        FaultSpec("accel-y-bias", 1.0, -160.0)
    with pytest.raises(ValueError, match="factor"):
        FaultSpec("hover-rpm-scaled", 1.0, 1.0)
    with pytest.raises(ValueError, match="takes no parameter"):
        FaultSpec("accel-z-stuck", 1.0, 1.0)


# ------------------------------------------------------------------ laws
def test_hover_rpm_laws_and_separation_from_the_pusher():
    for text, want in (("hover-rpm-zero@1/2", 0.0), ("hover-rpm-scaled@1:0.5/2", 1500.0),
                       ("hover-rpm-frozen@1/2", 2900.0)):
        inj = FaultInjector([parse_fault(text)])
        assert inj.hover_rpm(0.9, 2900.0) == 2900.0
        assert inj.hover_rpm(1.0, 3000.0) == want
        assert inj.hover_rpm(2.9, 3000.0) == want
        assert inj.hover_rpm(3.0, 3100.0) == 3100.0  # recovered
        # the pusher stream does not see a hover fault
        assert inj.rpm(1.5, 5000.0) == 5000.0
    pusher = FaultInjector([parse_fault("rpm-zero@1/2")])
    assert pusher.hover_rpm(1.5, 3000.0) == 3000.0 and pusher.rpm(1.5, 5000.0) == 0.0


def test_accel_laws_touch_one_axis():
    a0, a1 = (0.1, -0.2, -9.8), (0.3, -0.1, -9.7)
    bias = FaultInjector([parse_fault("accel-y-bias@1:2/2")])
    assert bias.accel(0.5, a0) == a0
    assert bias.accel(1.0, a1) == pytest.approx((0.3, 1.9, -9.7))
    assert bias.accel(3.0, a1) == a1
    stuck = FaultInjector([parse_fault("accel-z-stuck@1/2")])
    assert stuck.accel(0.5, a0) == a0
    assert stuck.accel(1.0, a1) == (0.3, -0.1, -9.8)  # z held from before the onset
    assert stuck.accel(2.0, (1.0, 2.0, -3.0)) == (1.0, 2.0, -9.8)
    assert stuck.accel(3.0, a1) == a1
    # the second stuck episode holds its own last healthy value
    stuck2 = FaultInjector([parse_fault("accel-x-stuck@0/1"), parse_fault("accel-x-bias@2:1/1")])
    assert stuck2.accel(0.0, a0) == a0  # no value before the onset: the first one
    assert stuck2.accel(0.5, a1) == (0.1, -0.1, -9.7)
    assert stuck2.accel(2.5, a1) == pytest.approx((1.3, -0.1, -9.7))
    # an accel fault leaves the other sensors alone, and vice versa
    assert bias.rpm(1.5, 4000.0) == 4000.0 and bias.hover_rpm(1.5, 4000.0) == 4000.0
    assert FaultInjector([parse_fault("hover-rpm-zero@0")]).accel(1.0, a1) == a1


# ------------------------------------------------------------------ tlog rewriter
T0 = 1_700_000_000.0
N = 40  # 4 s at 10 Hz
#: SERVO5-8; the quadplane maps 1000-2000 us to 0-8000 RPM: a mean of 4896 RPM
HOVER_PWMS = (1600, 1608, 1616, 1624)


def _esc(mav, base_rpm: int, k: int, cls: str):
    enc = getattr(mav, f"esc_telemetry_{cls}_encode")
    return enc([40] * 4, [2400] * 4, [100] * 4, [10] * 4,
               [base_rpm + 10 * j + k for j in range(4)], [0] * 4)


def _tiny_log() -> bytes:
    """4 s of an autopilot (system 1, component 1) at 10 Hz -- the IMU messages, ESC 1-8,
    the servo outputs, ATTITUDE -- plus a companion's HIGHRES_IMU (component 191)."""
    ap = new_parser(1, 1)
    comp = new_parser(1, 191)
    fh = io.BytesIO()
    write_record(fh, T0, ap.heartbeat_encode(1, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3)
                 .pack(ap))
    for k in range(N):
        t = T0 + 0.01 + 0.1 * k
        ms = int(100 * k)
        ax, ay, az = 0.5 + 0.01 * k, -0.3 + 0.02 * k, -9.7 - 0.01 * k
        msgs = [
            ap.highres_imu_encode(ms * 1000, ax, ay, az, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4,
                                  950.0, 1.0, 100.0, 20.0, 0x1FFF),
            ap.scaled_imu_encode(ms, int(round(ax / MG_TO_MPS2)), int(round(ay / MG_TO_MPS2)),
                                 int(round(az / MG_TO_MPS2)), 10, 20, 30, 1, 2, 3, 2000),
            ap.scaled_imu2_encode(ms, 51, -31, -989, 10, 20, 30, 1, 2, 3, 2000),
            ap.raw_imu_encode(ms * 1000, 52, -32, -990 - k, 11, 21, 31, 1, 2, 3, 0, 0),
            ap.attitude_encode(ms, 0.01, 0.02, 0.03, 0.0, 0.0, 0.0),
            _esc(ap, 4000, k, "1_to_4"),
            _esc(ap, 6000, k, "5_to_8"),
            ap.servo_output_raw_encode(ms * 1000, 0, 1500, 1500, 1700, 1500,
                                       *HOVER_PWMS, 1300),
            comp.highres_imu_encode(ms * 1000, ax, ay, az, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                    950.0, 1.0, 100.0, 20.0, 0x1FFF),
        ]
        for j, m in enumerate(msgs):
            write_record(fh, t + 0.001 * j, m.pack(ap if j < len(msgs) - 1 else comp))
    return fh.getvalue()


def _rewrite(faults, **kw):
    src = _tiny_log()
    out = io.BytesIO()
    stats = rewrite_tlog(src, out, faults, **kw)
    return src, out.getvalue(), stats


def _pairs(src: bytes, dst: bytes):
    """(rel time, type, component, original message, rewritten message, same bytes)."""
    a = list(iter_tlog(src))
    st = TlogStats()
    b = list(iter_tlog(dst, st))
    assert st.bad_frames == 0 and len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        assert ra.rx_s == rb.rx_s and ra.msg.get_type() == rb.msg.get_type()
        yield (ra.rx_s - a[0].rx_s, ra.msg.get_type(), ra.msg.get_header().srcComponent,
               ra.msg, rb.msg, ra.raw == rb.raw)


def _window(rel: float, t0: float, t1: float) -> bool:
    return t0 <= rel < t1


def _decode(buf: bytes, inputs) -> list[tuple[float, S.Sample]]:
    """(rel time, sample) the decoder makes of the autopilot's frames (the companion's
    are left out)."""
    dec = Decoder(inputs)
    return [(r.rx_s - T0, s) for r in iter_tlog(buf, wanted_ids=dec.wanted_ids)
            if r.msg.get_header().srcComponent == 1 for s in dec.decode(r.msg, r.rx_s)]


def test_rewrite_accel_bias_changes_one_axis_of_every_imu_message():
    src, dst, stats = _rewrite(["accel-x-bias@1:2/2"])
    assert set(stats.changed) == {"HIGHRES_IMU", "SCALED_IMU", "SCALED_IMU2", "RAW_IMU"}
    assert all(v == 20 for v in stats.changed.values())
    mg = 2.0 / MG_TO_MPS2
    for rel, mtype, compid, a, b, same in _pairs(src, dst):
        if mtype not in ACCEL_UNIT_MPS2 or compid != 1 or not _window(rel, 1.0, 3.0):
            assert same, (rel, mtype, compid)
            continue
        assert (b.yacc, b.zacc) == (a.yacc, a.zacc)
        assert (b.xgyro, b.ygyro, b.zgyro) == (a.xgyro, a.ygyro, a.zgyro)
        if mtype == "HIGHRES_IMU":
            assert b.xacc == pytest.approx(a.xacc + 2.0, abs=1e-5)
            assert (b.abs_pressure, b.diff_pressure) == (a.abs_pressure, a.diff_pressure)
        else:  # mG, int16
            assert b.xacc == a.xacc + round(mg)
            assert (b.xmag, b.ymag, b.zmag) == (a.xmag, a.ymag, a.zmag)


def test_rewrite_accel_stuck_holds_the_last_value_and_the_decoder_reads_it():
    src, dst, stats = _rewrite(["accel-z-stuck@1/2"])
    assert set(stats.changed) == {"HIGHRES_IMU", "SCALED_IMU", "RAW_IMU"}  # IMU2's z is constant
    last: dict[str, float] = {}
    for rel, mtype, compid, a, b, same in _pairs(src, dst):
        if mtype not in ACCEL_UNIT_MPS2 or compid != 1:
            assert same
            continue
        if rel < 1.0:
            last[mtype] = a.zacc
        if _window(rel, 1.0, 3.0):
            assert b.zacc == last[mtype] and (b.xacc, b.yacc) == (a.xacc, a.yacc)
        else:
            assert same
    # what the decoder makes of it (HIGHRES_IMU first, m/s^2)
    held = [s.accel_frd_mps2[2] for t, s in _decode(dst, VSQP)
            if isinstance(s, S.ImuSample) and _window(t, 1.0, 3.0)]
    assert len(held) == 20 and len(set(held)) == 1
    assert held[0] == pytest.approx(-9.7 - 0.01 * 9, abs=1e-5)


def test_rewrite_hover_rpm_on_esc_telemetry_leaves_the_pusher():
    src, dst, stats = _rewrite(["hover-rpm-zero@1/2"], inputs=VSQP)
    assert stats.changed == {"ESC_TELEMETRY_1_TO_4": 20}
    for rel, mtype, _, a, b, same in _pairs(src, dst):
        if mtype == "ESC_TELEMETRY_1_TO_4" and _window(rel, 1.0, 3.0):
            assert list(b.rpm) == [0, 0, 0, 0]
            assert list(b.voltage) == list(a.voltage) and list(b.current) == list(a.current)
        else:
            assert same, (rel, mtype)
    # and the pusher kinds, given the profile, act on the pusher's ESC only
    src, dst, stats = _rewrite(["rpm-scaled@1:0.5/2"], inputs=VSQP)
    assert stats.changed == {"ESC_TELEMETRY_5_TO_8": 20}
    for rel, mtype, _, a, b, same in _pairs(src, dst):
        if mtype == "ESC_TELEMETRY_5_TO_8" and _window(rel, 1.0, 3.0):
            assert list(b.rpm) == [round(0.5 * a.rpm[0]), *a.rpm[1:]]
        else:
            assert same


def test_rewrite_hover_rpm_frozen_on_esc_holds_each_rotor():
    src, dst, _ = _rewrite(["hover-rpm-frozen@1/2"], inputs=VSQP)
    before = None
    for rel, mtype, _, a, b, _same in _pairs(src, dst):
        if mtype != "ESC_TELEMETRY_1_TO_4":
            continue
        if rel < 1.0:
            before = list(a.rpm)
        elif rel < 3.0:
            assert list(b.rpm) == before
        else:
            assert list(b.rpm) == list(a.rpm)


def test_rewrite_hover_rpm_on_servo_outputs_in_rpm_units():
    src, dst, stats = _rewrite(["hover-rpm-scaled@1:0.5/2"], inputs=QUADPLANE)
    assert stats.changed == {"SERVO_OUTPUT_RAW": 20}
    for rel, mtype, _, a, b, same in _pairs(src, dst):
        if mtype == "SERVO_OUTPUT_RAW" and _window(rel, 1.0, 3.0):
            # 1000-2000 us <-> 0-8000 RPM: half the RPM is 1000 + (pwm - 1000) / 2
            assert [b.servo5_raw, b.servo6_raw, b.servo7_raw, b.servo8_raw] == [
                1300, 1304, 1308, 1312]
            assert (b.servo3_raw, b.servo9_raw) == (a.servo3_raw, a.servo9_raw)
        else:
            assert same
    src, dst, _ = _rewrite(["hover-rpm-zero@1/2"], inputs=QUADPLANE)
    for rel, mtype, _, _a, b, _same in _pairs(src, dst):
        if mtype == "SERVO_OUTPUT_RAW":
            got = [b.servo1_raw, b.servo2_raw, b.servo3_raw, b.servo4_raw, b.servo5_raw,
                   b.servo6_raw, b.servo7_raw, b.servo8_raw, b.servo9_raw]
            hover = [1000] * 4 if _window(rel, 1.0, 3.0) else list(HOVER_PWMS)
            assert got == [1500, 1500, 1700, 1500, *hover, 1300]
    # the decoder reads the hover RPM at 0 in the window
    hov = [(t, s.rpm) for t, s in _decode(dst, QUADPLANE)
           if isinstance(s, S.RpmSample) and s.group == "hover"]
    assert {v for t, v in hov if _window(t, 1.0, 3.0)} == {0.0}
    assert {v for t, v in hov if not _window(t, 1.0, 3.0)} == {4896.0}


def test_rewrite_servo_output_not_driven_is_kept():
    """A servo output at 0 us is not driven (the decoder skips it): a fault leaves it."""
    inputs = InputsSection(hover_rpm=[{
        "message": "SERVO_OUTPUT_RAW", "indices": [5, 6, 7, 8, 10], "raw_min": 1000,
        "raw_max": 2000, "value_min": 0, "value_max": 8000}])
    src, dst, stats = _rewrite(["hover-rpm-zero@1/2"], inputs=inputs)
    assert stats.changed == {"SERVO_OUTPUT_RAW": 20}
    for _rel, mtype, _, a, b, _same in _pairs(src, dst):
        if mtype == "SERVO_OUTPUT_RAW":
            assert a.servo10_raw == 0 and b.servo10_raw == 0


def test_rewrite_hover_rpm_needs_the_inputs():
    with pytest.raises(ValueError, match="hover-rpm faults need the profile's inputs"):
        _rewrite(["hover-rpm-zero@1"])
    with pytest.raises(ValueError, match="inputs.hover_rpm has no"):
        _rewrite(["hover-rpm-zero@1"], inputs=load_profile("fixedwing").inputs)
    # without the profile the pusher kinds act on every ESC channel (as before)
    src, dst, stats = _rewrite(["rpm-zero@1/2"])
    assert stats.changed == {"ESC_TELEMETRY_1_TO_4": 20, "ESC_TELEMETRY_5_TO_8": 20}


def test_inject_cli_hover_rpm(tmp_path, capsys):
    log = tmp_path / "in.tlog"
    log.write_bytes(_tiny_log())
    out = tmp_path / "out.tlog"
    assert cli_main(["inject", str(log), "--out", str(out), "--fault", "hover-rpm-zero@1"]) == 2
    assert "need --profile" in capsys.readouterr().err and not out.exists()
    assert cli_main(["inject", str(log), "--out", str(out), "--fault", "hover-rpm-zero@1/2",
                     "--profile", "vsqp"]) == 0
    assert "ESC_TELEMETRY_1_TO_4 20" in capsys.readouterr().out
    assert cli_main(["inject", str(log), "--out", str(tmp_path / "o2.tlog"), "--fault",
                     "hover-rpm-zero@1", "--profile", "fixedwing"]) == 2
    assert "hover_rpm has no" in capsys.readouterr().err


# ------------------------------------------------------------------ simulator
def _decoded(tlog, inputs):
    dec = Decoder(inputs)
    hov, acc = [], []
    t0 = None
    for r in iter_tlog(tlog, wanted_ids=dec.wanted_ids):
        t0 = r.rx_s if t0 is None else t0
        for s in dec.decode(r.msg, r.rx_s):
            if isinstance(s, S.RpmSample) and s.group == "hover":
                hov.append((r.rx_s - t0, s.rpm))
            elif isinstance(s, S.ImuSample):
                acc.append((r.rx_s - t0, *s.accel_frd_mps2))
    return np.array(hov), np.array(acc)


def _fly(tmp_path, name, scenario, duration, faults):
    tlog, truth = tmp_path / f"{name}.tlog", tmp_path / f"{name}.csv"
    simulate_to_files(SimConfig(scenario, seed=3, duration_s=duration, faults=faults),
                      tlog, truth)
    with truth.open() as fh:
        rows = list(csv.DictReader(fh))
    return tlog, rows


def test_sim_hover_rpm_and_accel_faults_show_in_the_decoded_inputs(tmp_path):
    # onsets off the 50 Hz IMU / 10 Hz ESC grids, so no sample sits on a boundary
    faults = ["hover-rpm-zero@28.01/5", "accel-x-bias@50.01:2/5", "accel-z-stuck@60.01/5"]
    good, _ = _fly(tmp_path, "good", "vsqp-transition", 90.0, [])
    bad, rows = _fly(tmp_path, "bad", "vsqp-transition", 90.0, faults)
    h0, a0 = _decoded(good, VSQP)
    h1, a1 = _decoded(bad, VSQP)
    # hover RPM: 0 during the fault, the healthy reading outside it
    assert np.array_equal(h0[:, 0], h1[:, 0])
    win = (h1[:, 0] >= 28.01) & (h1[:, 0] < 33.01)
    assert win.sum() >= 45 and np.all(h1[win, 1] == 0.0) and np.all(h0[win, 1] > 2000.0)
    assert np.array_equal(h0[~win, 1], h1[~win, 1])
    # accel: the same samples; x offset by 2 m/s^2 in its window, z held in its own
    assert np.array_equal(a0[:, 0], a1[:, 0])
    wx = (a1[:, 0] >= 50.01) & (a1[:, 0] < 55.01)
    wz = (a1[:, 0] >= 60.01) & (a1[:, 0] < 65.01)
    assert wx.sum() >= 245 and wz.sum() >= 245
    np.testing.assert_allclose(a1[wx, 1] - a0[wx, 1], 2.0, atol=1e-5)
    np.testing.assert_array_equal(a1[~wx, 1], a0[~wx, 1])
    np.testing.assert_array_equal(a1[:, 2], a0[:, 2])  # y never faulted
    assert len(set(a1[wz, 3])) == 1 and np.std(a0[wz, 3]) > 0.05
    assert a1[wz, 3][0] == a0[np.flatnonzero(wz)[0] - 1, 3]  # the last healthy sample
    np.testing.assert_array_equal(a1[~wz, 3], a0[~wz, 3])
    # truth: rpm_fault marks the hover RPM fault; accel faults add no column
    t = np.array([float(r["t_s"]) for r in rows])
    t -= t[0]
    rpm_fault = np.array([int(r["rpm_fault"]) for r in rows])
    assert np.array_equal(rpm_fault == 1, (t >= 28.01) & (t < 33.01))
    assert "accel_fault" not in rows[0]


def test_sim_hover_rpm_fault_on_servo_outputs_for_the_quadplane(tmp_path):
    good, _ = _fly(tmp_path, "good", "quadplane-mission", 60.0, [])
    bad, _ = _fly(tmp_path, "bad", "quadplane-mission", 60.0, ["hover-rpm-scaled@30.01:0.5/5"])
    h0, _ = _decoded(good, QUADPLANE)
    h1, _ = _decoded(bad, QUADPLANE)
    assert np.array_equal(h0[:, 0], h1[:, 0])
    win = (h1[:, 0] >= 30.01) & (h1[:, 0] < 35.01)
    assert win.sum() >= 45 and np.all(h0[win, 1] > 1000.0)
    # PWM whole microseconds: 8 RPM steps, and 4 of them in a mean
    np.testing.assert_allclose(h1[win, 1], 0.5 * h0[win, 1], atol=8.0)
    np.testing.assert_array_equal(h1[~win, 1], h0[~win, 1])
    assert not math.isnan(h1[win, 1].mean())
