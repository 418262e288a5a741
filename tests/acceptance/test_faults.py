"""Fault specs, fault laws and the tlog rewriter (on the shared real flight)."""

from __future__ import annotations

import io
import math
import os
import struct
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
from conftest import ALFA, SITL_PLANE

from synthair_companion.core import samples as S
from synthair_companion.faults import FaultInjector, FaultSpec, parse_fault, rewrite_tlog
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.dialect import frame_length, mavlink, new_parser
from synthair_companion.mavlink.encode import repack
from synthair_companion.mavlink.tlog import TlogStats, iter_tlog, write_record
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile

PITOT_TYPES = {"SCALED_PRESSURE", "AIRSPEED", "VFR_HUD"}
GNSS_TYPES = {"GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "GPS_RAW_INT"}
PITOT_IDS = frozenset(getattr(mavlink, f"MAVLINK_MSG_ID_{n}") for n in PITOT_TYPES)
GNSS_IDS = frozenset(getattr(mavlink, f"MAVLINK_MSG_ID_{n}") for n in GNSS_TYPES)


# ------------------------------------------------------------------ parse_fault
@pytest.mark.parametrize(
    "text, kind, t, param, dur",
    [
        ("pitot-drop@60", "pitot-drop", 60.0, None, None),
        (" pitot-const@12.5:8.5 ", "pitot-const", 12.5, 8.5, None),
        ("pitot-ramp@60:-2.5/20", "pitot-ramp", 60.0, -2.5, 20.0),
        ("pitot-drift@0:-0.1", "pitot-drift", 0.0, -0.1, None),
        ("pitot-frozen@3/1", "pitot-frozen", 3.0, None, 1.0),
        ("pitot-noise@4", "pitot-noise", 4.0, 2.0, 5.0),  # defaults: sigma 2 m/s, 5 s
        ("pitot-noise@4:3/2", "pitot-noise", 4.0, 3.0, 2.0),
        ("pitot-intermittent@1/20", "pitot-intermittent", 1.0, 1.0, 20.0),
        ("gnss-loss@30:5", "gnss-loss", 30.0, None, 5.0),
        ("gnss-loss@30/5", "gnss-loss", 30.0, None, 5.0),
        ("gnss-loss@30", "gnss-loss", 30.0, None, None),
        ("gnss-frozen@30/5", "gnss-frozen", 30.0, None, 5.0),
        ("GNSS-ZERO@30/5", "gnss-zero", 30.0, None, 5.0),
        ("rpm-zero@1e1", "rpm-zero", 10.0, None, None),
        ("skew-stuck@7", "skew-stuck", 7.0, None, None),
    ],
)
def test_parse_fault_valid(text, kind, t, param, dur):
    f = parse_fault(text)
    assert (f.kind, f.t_start_s, f.param, f.duration_s) == (kind, t, param, dur)
    assert parse_fault(str(f)) == f  # canonical text round-trips


@pytest.mark.parametrize(
    "text, words",
    [
        ("pitot-drop", "expected KIND@T"),
        ("pitot-melt@3", "unknown kind"),
        ("pitot-drop@", "missing onset"),
        ("pitot-drop@abc", "not a number"),
        ("pitot-drop@-1", ">= 0"),
        ("pitot-drop@inf", "finite"),
        ("pitot-drop@1:3", "takes no parameter"),
        ("pitot-const@1", "needs :PARAM"),
        ("pitot-ramp@1", "needs :PARAM"),
        ("pitot-ramp@1:0", "nonzero"),
        ("pitot-const@1:-2", ">= 0 m/s"),
        ("pitot-noise@1:0", "> 0"),
        ("pitot-drop@1/0", "duration must be > 0"),
        ("pitot-drop@1/", "empty duration"),
        ("pitot-ramp@1:", "empty parameter"),
        ("gnss-loss@1:5/6", "given twice"),
        ("pitot-ramp@1:x", "not a number"),
    ],
)
def test_parse_fault_errors(text, words):
    with pytest.raises(ValueError) as exc:
        parse_fault(text)
    assert words in str(exc.value)
    assert repr(text.strip()) in str(exc.value) or text.strip() in str(exc.value)


def test_spec_direct_construction_is_validated():
    with pytest.raises(ValueError, match="unknown fault kind"):
        FaultSpec("pitot-melt", 1.0)
    with pytest.raises(ValueError, match="needs a parameter"):
        FaultSpec("pitot-ramp", 1.0)
    with pytest.raises(ValueError, match="duration_s"):
        FaultSpec("gnss-loss", 1.0, 5.0)


# ------------------------------------------------------------------ laws
def _series(text, values, times, seed=0, stream="pitot"):
    inj = FaultInjector([parse_fault(text)], seed=seed)
    return [inj.airspeed(t, v, stream) for t, v in zip(times, values, strict=True)]


def test_activity_window_and_recovery():
    f = parse_fault("pitot-drop@10/5")
    assert not f.active(9.999) and f.active(10.0) and f.active(14.999) and not f.active(15.0)
    assert math.isinf(parse_fault("pitot-drop@10").t_end_s)
    times = [8.0, 10.0, 12.0, 15.0, 16.0]
    assert _series("pitot-drop@10/5", [20.0] * 5, times) == [20.0, 0.0, 0.0, 20.0, 20.0]


def test_pitot_laws():
    times = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 12.0]
    v = [20.0, 21.0, 22.0, 20.0, 18.0, 20.0, 20.0]
    assert _series("pitot-const@1:7.5", v, times)[1:] == [7.5] * 6
    # ramp: healthy + R (t - t0), floored at 0
    assert _series("pitot-ramp@1:-2.5", v, times) == pytest.approx(
        [20.0, 21.0, 19.5, 15.0, 10.5, 10.0, 0.0])
    # drift: scale 1 + R (t - t0) / V0 with V0 = 21 (healthy at the first active sample)
    got = _series("pitot-drift@1:-0.5", v, times)
    want = [20.0] + [vi * max(0.0, 1 - 0.5 * (t - 1) / 21.0) for t, vi in zip(times[1:], v[1:],
                                                                              strict=True)]
    assert got == pytest.approx(want)
    # frozen holds the last value before the onset
    assert _series("pitot-frozen@1.5/2", v, times) == [20.0, 21.0, 21.0, 21.0, 18.0, 20.0, 20.0]
    # intermittent: 0 for the first half of each period
    ts = np.arange(0.0, 4.0, 0.25)
    got = _series("pitot-intermittent@1:1/2", [20.0] * len(ts), list(ts))
    zero = [(1.0 <= t < 3.0) and ((t - 1.0) % 1.0) < 0.5 for t in ts]
    assert [g == 0.0 for g in got] == zero


def test_noise_is_seeded_and_has_the_given_sigma():
    ts = list(np.arange(0.0, 60.0, 0.01))
    a = np.array(_series("pitot-noise@0:1.5/50", [30.0] * len(ts), ts, seed=7))
    b = np.array(_series("pitot-noise@0:1.5/50", [30.0] * len(ts), ts, seed=7))
    c = np.array(_series("pitot-noise@0:1.5/50", [30.0] * len(ts), ts, seed=8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    inside = np.array(ts) < 50.0
    err = a[inside] - 30.0
    assert abs(err.mean()) < 0.05 and err.std() == pytest.approx(1.5, rel=0.03)
    assert np.all(a[~inside] == 30.0)
    # streams draw independently
    inj = FaultInjector([parse_fault("pitot-noise@0:1")], seed=7)
    x = [inj.airspeed(t, 30.0, "A") for t in ts[:100]]
    y = [inj.airspeed(t, 30.0, "B") for t in ts[:100]]
    assert x != y


def test_gnss_rpm_skew_laws():
    inj = FaultInjector([parse_fault("gnss-frozen@1/2"), parse_fault("rpm-zero@1/2"),
                         parse_fault("skew-stuck@1/2")])
    vel = [(float(i), 1.0, -0.5) for i in range(5)]
    assert [inj.velocity(t, v) for t, v in enumerate(vel)] == [vel[0], vel[0], vel[0], vel[3],
                                                                vel[4]]
    assert [inj.rpm(t, 5000.0 + t) for t in range(5)] == [5000.0, 0.0, 0.0, 5003.0, 5004.0]
    assert [inj.skew(t, 1.0 + t) for t in range(5)] == [1.0, 1.0, 1.0, 4.0, 5.0]
    # a frozen RPM holds the last healthy reading, a scaled one reads K times the truth
    held = FaultInjector([parse_fault("rpm-frozen@1/2")])
    assert [held.rpm(t, 5000.0 + t) for t in range(5)] == [5000.0, 5000.0, 5000.0, 5003.0,
                                                           5004.0]
    half = FaultInjector([parse_fault("rpm-scaled@1:0.5/2")])
    assert [half.rpm(t, 5000.0) for t in range(4)] == [5000.0, 2500.0, 2500.0, 5000.0]
    for bad in ("rpm-scaled@1", "rpm-scaled@1:1", "rpm-scaled@1:-0.5", "rpm-frozen@1:2"):
        with pytest.raises(ValueError, match="rpm-"):
            parse_fault(bad)
    # a fault for another sensor passes values through
    assert inj.airspeed(1.5, 20.0) == 20.0
    z = FaultInjector([parse_fault("gnss-zero@0")])
    assert z.velocity(1.0, (3.0, 4.0, math.nan))[:2] == (0.0, 0.0)
    assert math.isnan(z.velocity(1.0, (3.0, 4.0, math.nan))[2])
    loss = FaultInjector([parse_fault("gnss-loss@1:2")])
    assert [loss.velocity(t, (1.0, 0.0, 0.0)) is None for t in range(5)] == [
        False, True, True, False, False]


# ------------------------------------------------------------------ real flight
@pytest.fixture(scope="module")
def alfa() -> bytes:
    return ALFA.read_bytes()


def _records(buf: bytes):
    return list(iter_tlog(buf, keep_unknown=True))


class Rec(NamedTuple):
    offset: int
    rx_s: float
    raw: bytes
    mtype: str


_NAMES = {getattr(mavlink, n): n[len("MAVLINK_MSG_ID_"):] for n in dir(mavlink)
          if n.startswith("MAVLINK_MSG_ID_")}


def _split(buf: bytes) -> list[Rec]:
    """Every record, split by frame lengths without decoding (the shared flight has no
    damaged record); the message type from the header."""
    out, pos = [], 0
    while pos < len(buf):
        n = frame_length(buf, pos + 8)
        assert n is not None, f"no frame at {pos}"
        raw = buf[pos + 8 : pos + 8 + n]
        mid = raw[5] if raw[0] == 0xFE else raw[7] | raw[8] << 8 | raw[9] << 16
        out.append(Rec(pos, struct.unpack_from(">Q", buf, pos)[0] * 1e-6, raw, _NAMES[mid]))
        pos += 8 + n
    return out


@pytest.fixture(scope="module")
def alfa_records(alfa):
    return _split(alfa)


def _mavutil_errors(buf: bytes, tmp_path: Path) -> tuple[int, int, int]:
    """pymavlink mavutil over a tlog: (BAD_DATA count, BAD_DATA other than mavutil's tlog
    'Bad prefix' resynchronisation, i.e. CRC/length errors, messages)."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    p = tmp_path / "check.tlog"
    p.write_bytes(buf)
    m = mavutil.mavlink_connection(str(p), dialect="ardupilotmega", robust_parsing=True)
    bad = other = n = 0
    while (msg := m.recv_msg()) is not None:
        n += 1
        if msg.get_type() == "BAD_DATA":
            bad += 1
            if "Bad prefix" not in str(getattr(msg, "reason", "")):
                other += 1
    m.close()
    return bad, other, n


@pytest.fixture(scope="module")
def alfa_mavutil(alfa, tmp_path_factory):
    return _mavutil_errors(alfa, tmp_path_factory.mktemp("mavutil"))


def _slice(buf: bytes, recs, t0: float, start: float, end: float) -> bytes:
    """The records with start <= t - t0 < end, as a tlog of their own."""
    a = next(r.offset for r in recs if r.rx_s - t0 >= start)
    b = next((r.offset for r in recs if r.rx_s - t0 >= end), len(buf))
    return buf[a:b]


def _pitot(buf: bytes) -> dict[float, tuple[str, float]]:
    """rx_s -> (source, EAS) of every pitot sample the Decoder produces."""
    dec = Decoder(load_profile("kinematic").inputs)
    out = {}
    for rec in iter_tlog(buf, wanted_ids=Decoder.WANTED):
        for s in dec.decode(rec.msg, rec.rx_s):
            if isinstance(s, S.PitotSample):
                out[rec.rx_s] = (s.source, s.eas_mps)
    return out


@pytest.fixture(scope="module")
def alfa_pitot(alfa):
    return _pitot(alfa)


T0, DUR = 40.0, 20.0


@pytest.mark.parametrize(
    "spec",
    [f"pitot-drop@{T0}/{DUR}", f"pitot-const@{T0}:6.5/{DUR}", f"pitot-ramp@{T0}:-2.5/{DUR}",
     f"pitot-drift@{T0}:-0.1/{DUR}", f"pitot-frozen@{T0}/{DUR}", f"pitot-noise@{T0}:3/{DUR}",
     f"pitot-intermittent@{T0}:2/{DUR}"],
)
def test_rewrite_real_flight_pitot(spec, alfa, alfa_records, alfa_pitot, alfa_mavutil,
                                   tmp_path):
    fault = parse_fault(spec)
    out = io.BytesIO()
    stats = rewrite_tlog(alfa, out, [fault], seed=3)
    buf = out.getvalue()
    t0 = stats.t0_rx_s
    assert stats.ratio == pytest.approx(1.898, abs=1e-3) and stats.ratio_source == (
        "AIRSPEED_AUTOCAL")
    assert set(stats.changed) <= PITOT_TYPES and stats.changed.get("SCALED_PRESSURE", 0) > 90
    assert not stats.dropped and not stats.signed_unchanged

    # framing: zero CRC errors (every pitot frame decoded with its CRC checked; the
    # others are compared byte for byte below), same records, timestamps and bytes
    # outside the window
    st = TlogStats()
    n_pitot = sum(1 for r in iter_tlog(buf, st, wanted_ids=PITOT_IDS)
                  if r.msg.get_type() in PITOT_TYPES)
    assert st.bad_frames == 0 and st.resyncs == 0 and st.records == len(alfa_records)
    assert n_pitot == sum(1 for r in alfa_records if r.mtype in PITOT_TYPES)
    recs = _split(buf)
    assert len(recs) == len(alfa_records) == stats.records_out
    n_changed = 0
    for a, b in zip(alfa_records, recs, strict=True):
        assert a.rx_s == b.rx_s
        if a.raw != b.raw:
            n_changed += 1
            assert a.mtype in PITOT_TYPES
            assert fault.active(a.rx_s - t0)
            assert b.raw[:6] == bytes((a.raw[0], b.raw[1])) + a.raw[2:6]  # v1 header kept
    assert n_changed == sum(stats.changed.values())
    first = next(i for i, (a, b) in enumerate(zip(alfa, buf, strict=False)) if a != b)
    assert all(r.rx_s - t0 >= T0 for r in alfa_records if r.offset >= first)
    # pymavlink mavutil: the whole file once, the fault window for every kind
    if fault.kind == "pitot-drop":
        bad, other, n = _mavutil_errors(buf, tmp_path)
        assert other == 0 and alfa_mavutil[1] == 0 and (bad, n) == (alfa_mavutil[0],
                                                                   alfa_mavutil[2])
    win = _slice(buf, recs, t0, T0 - 1.0, T0 + DUR + 1.0)
    win0 = _slice(alfa, alfa_records, t0, T0 - 1.0, T0 + DUR + 1.0)
    bad, other, n = _mavutil_errors(win, tmp_path)
    assert other == 0 and (bad, n) == _mavutil_errors(win0, tmp_path)[::2]

    # the decoded pitot follows the law
    faulty = _pitot(buf)
    assert faulty.keys() == alfa_pitot.keys()
    rows = sorted((t - t0, alfa_pitot[t][1], faulty[t][1]) for t in faulty
                  if faulty[t][0] == "SCALED_PRESSURE")
    before = [(t, h) for t, h, _ in rows if t < T0]
    inside = [(t, h, f) for t, h, f in rows if T0 <= t < T0 + DUR]
    assert all(h == f for t, h, f in rows if not T0 <= t < T0 + DUR)
    assert len(inside) > 150
    t_, h_, f_ = (np.array(x) for x in zip(*inside, strict=True))
    if fault.kind == "pitot-drop":
        assert np.all(f_ < 1e-3)
    elif fault.kind == "pitot-const":
        assert np.allclose(f_, 6.5, atol=1e-3)
    elif fault.kind == "pitot-ramp":
        assert np.allclose(f_, np.maximum(h_ - 2.5 * (t_ - T0), 0.0), atol=2e-3)
        assert np.any(f_ == 0.0)  # floored
    elif fault.kind == "pitot-drift":
        v0 = h_[0]
        assert np.allclose(f_, h_ * (1 - 0.1 * (t_ - T0) / v0), atol=2e-3)
        assert (h_ - f_)[-1] == pytest.approx(0.1 * (t_[-1] - T0) * h_[-1] / v0, abs=2e-3)
    elif fault.kind == "pitot-frozen":
        assert np.allclose(f_, before[-1][1], atol=1e-3)
    elif fault.kind == "pitot-noise":
        err = f_ - h_
        assert abs(err.mean()) < 0.4 and err.std() == pytest.approx(3.0, rel=0.15)
        again = io.BytesIO()
        rewrite_tlog(alfa, again, [fault], seed=3)
        assert again.getvalue() == buf  # deterministic by seed
    elif fault.kind == "pitot-intermittent":
        off = ((t_ - T0) % 2.0) < 1.0
        assert np.all(f_[off] < 1e-3) and np.allclose(f_[~off], h_[~off], atol=1e-3)

    # VFR_HUD.airspeed carries the same law (checked on the kinds with a closed form)
    if fault.kind in ("pitot-drop", "pitot-const", "pitot-ramp"):
        dec = new_parser()
        for a, b in zip(alfa_records, recs, strict=True):
            if a.mtype != "VFR_HUD" or not fault.active(a.rx_s - t0):
                continue
            h, rel = dec.decode(bytearray(a.raw)).airspeed, a.rx_s - t0
            want = {"pitot-drop": 0.0, "pitot-const": 6.5,
                    "pitot-ramp": max(h - 2.5 * (rel - T0), 0.0)}[fault.kind]
            assert dec.decode(bytearray(b.raw)).airspeed == pytest.approx(want, abs=1e-4)


def test_pipeline_sees_the_drop(alfa):
    out = io.BytesIO()
    stats = rewrite_tlog(alfa, out, ["pitot-drop@50/10"])
    run = process_tlog(out.getvalue(), load_profile("kinematic"))
    t0 = stats.t0_rx_s
    tas = [(r.rx_s - t0, r.pitot_tas_mps) for r in run.results if r.pitot_tas_mps is not None]
    assert all(v == 0.0 for t, v in tas if 50.3 <= t < 60.0)
    assert all(v > 8.0 for t, v in tas if t < 49.9 or t >= 60.3)


def _velocities(buf: bytes) -> list[tuple[float, str, tuple[float, float, float]]]:
    dec = Decoder(load_profile("kinematic").inputs)
    out = []
    for rec in iter_tlog(buf, wanted_ids=Decoder.WANTED):
        for s in dec.decode(rec.msg, rec.rx_s):
            if isinstance(s, S.VelocitySample):
                out.append((rec.rx_s, s.source, s.vel_ned_mps))
    return out


@pytest.mark.parametrize("kind", ["gnss-zero", "gnss-frozen", "gnss-loss"])
def test_rewrite_real_flight_gnss(kind, alfa, alfa_records, tmp_path):
    fault = parse_fault(f"{kind}@70/5")
    out = io.BytesIO()
    stats = rewrite_tlog(alfa, out, [fault])
    buf = out.getvalue()
    t0 = stats.t0_rx_s
    st = TlogStats()
    n_gnss = sum(1 for r in iter_tlog(buf, st, wanted_ids=GNSS_IDS)
                 if r.msg.get_type() in GNSS_TYPES)
    assert st.bad_frames == 0
    recs = _split(buf)
    in_window = [r for r in alfa_records if r.mtype in GNSS_TYPES
                 and fault.active(r.rx_s - t0)]
    assert len(in_window) > 50
    if kind == "gnss-loss":
        assert len(recs) == len(alfa_records) - len(in_window) == stats.records_out
        assert sum(stats.dropped.values()) == len(in_window) and not stats.changed
        gone = {r.offset for r in in_window}
        kept = [r for r in alfa_records if r.offset not in gone]
        assert [r.raw for r in kept] == [r.raw for r in recs]
    else:
        assert len(recs) == len(alfa_records)
        assert set(stats.changed) <= GNSS_TYPES
        assert all(a.raw == b.raw or (a.mtype in GNSS_TYPES and fault.active(a.rx_s - t0))
                   for a, b in zip(alfa_records, recs, strict=True))
    assert n_gnss == sum(1 for r in recs if r.mtype in GNSS_TYPES)
    win = _slice(buf, recs, t0, 69.0, 76.0)
    bad, other, n = _mavutil_errors(win, tmp_path)
    bad0, _, n0 = _mavutil_errors(_slice(alfa, alfa_records, t0, 69.0, 76.0), tmp_path)
    assert other == 0 and bad == bad0
    assert n == n0 - (len(in_window) if kind == "gnss-loss" else 0)

    v0 = _velocities(alfa)
    v1 = _velocities(buf)
    # GLOBAL_POSITION_INT is the velocity the decoder uses on this log
    g0 = [(t, v) for t, s, v in v0 if s == "GLOBAL_POSITION_INT"]
    g1 = {t: v for t, s, v in v1 if s == "GLOBAL_POSITION_INT"}
    last_before = [v for t, v in g0 if t - t0 < 70][-1]
    for t, v in g0:
        rel = t - t0
        if not fault.active(rel):
            assert g1[t] == v
        elif kind == "gnss-zero":
            assert g1[t] == (0.0, 0.0, 0.0)
        elif kind == "gnss-frozen":
            assert g1[t] == last_before
        else:
            assert t not in g1
    if kind == "gnss-loss":
        assert not any(fault.active(t - t0) for t, _, _ in v1)


# ------------------------------------------------------------------ RPM (SITL log)
def test_rewrite_rpm_zero_on_sitl():
    buf = SITL_PLANE.read_bytes()
    out = io.BytesIO()
    stats = rewrite_tlog(buf, out, ["rpm-zero@100/10"])
    assert set(stats.changed) == {"ESC_TELEMETRY_1_TO_4", "RPM"}
    t0 = stats.t0_rx_s
    seen = {"in": 0, "out": 0}
    ids = frozenset({mavlink.MAVLINK_MSG_ID_RPM, mavlink.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4})
    orig = {(r.rx_s, r.msg.get_type()): r.msg for r in iter_tlog(buf, wanted_ids=ids)}
    st = TlogStats()
    for r in iter_tlog(out.getvalue(), st, wanted_ids=ids):
        o = orig[(r.rx_s, r.msg.get_type())]
        if 100.0 <= r.rx_s - t0 < 110.0:
            seen["in"] += 1
            if r.msg.get_type() == "RPM":
                assert r.msg.rpm1 == 0.0 and (o.rpm1 > 0)
            else:
                assert list(r.msg.rpm) == [0, 0, 0, 0]
        else:
            seen["out"] += 1
            assert r.raw == repack(o, r.raw)
            assert (list(r.msg.rpm) == list(o.rpm)) if r.msg.get_type() != "RPM" else (
                r.msg.rpm1 == o.rpm1)
    assert st.bad_frames == 0 and seen["in"] > 150 and seen["out"] > 1000


# ------------------------------------------------------------------ framing edge cases
def _synthetic_log() -> bytes:
    """v1 and v2 frames, a signed frame, a companion's AIRSPEED, a SKEW float, junk."""
    fh = io.BytesIO()
    ap = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    comp = mavlink.MAVLink(None, srcSystem=7, srcComponent=191)
    signer = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    signer.signing.link_id = 1
    signer.signing.timestamp = 1
    t = 1_700_000_000.0
    for i in range(50):
        ts = t + 0.1 * i
        ap.seq = (3 * i) % 256
        eas = 18.0 + 0.01 * i
        write_record(fh, ts, mavlink.MAVLink_scaled_pressure_message(
            i * 100, 950.0, eas * eas / 1.9936 / 100.0, 2000, 0).pack(ap, force_mavlink1=True))
        write_record(fh, ts + 0.001, mavlink.MAVLink_airspeed_message(
            0, eas, 2000, eas * eas / 1.9936, 2).pack(ap))
        write_record(fh, ts + 0.002, mavlink.MAVLink_airspeed_message(
            0, 22.0, 2000, 0.0, 0).pack(comp))
        write_record(fh, ts + 0.003, mavlink.MAVLink_named_value_float_message(
            i * 100, b"SKEW", 10.0 + i).pack(ap))
        write_record(fh, ts + 0.004, mavlink.MAVLink_vfr_hud_message(
            eas, 20.0, 90, 50, 100.0, 0.0).pack(signer))
        if i == 20:
            fh.write(b"\x00junk\xfe\x05")  # not a record: must be copied verbatim
    return fh.getvalue()


def test_rewrite_framing_edge_cases():
    buf = _synthetic_log()
    out = io.BytesIO()
    stats = rewrite_tlog(buf, out, ["pitot-const@0.95:5", "skew-stuck@1.95"])
    new = out.getvalue()
    assert stats.ratio_source == "default" and stats.ratio == 1.9936
    assert stats.signed_unchanged == {"VFR_HUD": 40}
    assert stats.changed == {"SCALED_PRESSURE": 40, "AIRSPEED": 40, "NAMED_VALUE_FLOAT": 30}
    assert b"\x00junk\xfe\x05" in new
    a, b = _records(buf), _records(new)
    assert len(a) == len(b) == 250
    for x, y in zip(a, b, strict=True):
        hx, hy = x.msg.get_header(), y.msg.get_header()
        assert (hx.srcSystem, hx.srcComponent, hx.seq, x.raw[0], x.rx_s) == (
            hy.srcSystem, hy.srcComponent, hy.seq, y.raw[0], y.rx_s)
        rel = x.rx_s - a[0].rx_s
        kind = x.msg.get_type()
        if kind == "AIRSPEED" and hx.srcComponent == 191:
            assert x.raw == y.raw  # the companion's own AIRSPEED is not the pitot
        elif kind == "VFR_HUD":
            assert x.raw == y.raw  # signed: left alone
        elif kind == "SCALED_PRESSURE":
            assert x.raw[0] == 0xFE and y.raw[1] == x.raw[1]  # still MAVLink 1
            want = 5.0 if rel >= 0.95 else math.sqrt(1.9936 * x.msg.press_diff * 100)
            assert math.sqrt(1.9936 * y.msg.press_diff * 100) == pytest.approx(want, rel=1e-5)
        elif kind == "AIRSPEED":
            if rel >= 0.95:
                assert y.msg.airspeed == pytest.approx(5.0)
                assert y.msg.raw_press == pytest.approx(25.0 / 1.9936, rel=1e-5)
            else:
                assert x.raw == y.raw
        elif kind == "NAMED_VALUE_FLOAT":
            assert y.msg.value == (29.0 if rel >= 1.95 else x.msg.value)
    # the signed frames still verify with the key
    chk = mavlink.MAVLink(None)
    chk.signing.secret_key = bytes(range(32))
    chk.signing.allow_unsigned_callback = lambda *_: True
    for r in b:
        if r.msg.get_type() == "VFR_HUD":
            assert chk.decode(bytearray(r.raw)).get_type() == "VFR_HUD"


def test_rewrite_ratio_argument_and_no_change():
    buf = _synthetic_log()
    out = io.BytesIO()
    stats = rewrite_tlog(buf, out, ["pitot-drop@100"])  # after the end of the log
    assert out.getvalue() == buf and not stats.changed and stats.first_change_rel_s is None
    out = io.BytesIO()
    stats = rewrite_tlog(buf, out, ["pitot-const@0:10"], ratio=2.5)
    assert stats.ratio_source == "argument"
    sp = [r.msg for r in _records(out.getvalue()) if r.msg.get_type() == "SCALED_PRESSURE"]
    assert all(math.sqrt(2.5 * m.press_diff * 100) == pytest.approx(10.0, rel=1e-5) for m in sp)
    with pytest.raises(ValueError):
        rewrite_tlog(buf, io.BytesIO(), ["pitot-drop@1"], ratio=-1.0)
