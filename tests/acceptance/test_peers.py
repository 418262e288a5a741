"""The re-implemented ArduPilot and PX4 pitot checks (peers.md): their published
timing on synthetic data, and their verdicts on the shared real flight."""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Iterator

import pytest
from conftest import ALFA, load_tool

from synthair_companion.faults import rewrite_tlog
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile

_peers = load_tool("peers")
ArduPilotAirspeedHealth = _peers.ArduPilotAirspeedHealth
PeerStep = _peers.PeerStep
Px4AirspeedValidator = _peers.Px4AirspeedValidator
peer_steps_from_run = _peers.peer_steps_from_run
run_peers = _peers.run_peers


def flight(pitot: Callable[[float], float | None], t_end: float, dt: float = 0.02,
           pitot_dt: float = 0.1, vel=(20.0, 0.0, 0.0), wind=(0.0, 0.0, 0.0),
           accel_z: float = -9.81, wind_from: float = 0.0) -> Iterator[PeerStep]:
    """Steps at 1/dt Hz, a pitot sampled at 1/pitot_dt Hz, straight and level."""
    last_t, last_v = None, None
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        if last_t is None or t - last_t >= pitot_dt - 1e-9:
            v = pitot(t)
            if v is not None:
                last_t, last_v = t, v
            elif t - last_t > 0.6:  # the pipeline's staleness: no reading any more
                last_v = None
        yield PeerStep(t_s=t, pitot_tas_mps=last_v, pitot_t_s=last_t,
                       ground_vel_ned_mps=vel, wind_ned_mps=wind if t >= wind_from else None,
                       wind_var=(0.01, 0.01, 0.01), accel_z_mps2=accel_z)


def feed(check, steps, until: Callable[[object], bool] | None = None) -> float | None:
    for s in steps:
        check.update(s)
        if until is not None and until(check):
            return s.t_s
    return None


def wiggle(t: float) -> float:
    """A healthy 20 m/s reading (never two identical values)."""
    return 20.0 + 0.3 * math.sin(1.3 * t)


# ------------------------------------------------------------------ ArduPilot
def bad_checks_to_disable() -> int:
    """p = 0.9^n < 0.1 (AP_Airspeed_Health)."""
    return math.ceil(math.log(0.1) / math.log(0.9))


def good_checks_to_reenable(p: float) -> int:
    """p_n = 1 - (1 - p) 0.98^n > 0.95."""
    return math.floor(math.log(0.05 / (1.0 - p)) / math.log(0.98)) + 1


@pytest.mark.parametrize("task_hz, period_s, disable_s, reenable_s", [
    # a fast scheduler: a check every 201 ms -> peers.md's "about 4.4 s" / "about 29 s"
    (1000.0, 0.201, 4.4, 29.0),
    # ArduPlane's 10 Hz read_airspeed task: every 300 ms -> the 6.6 s peers.md measured
    (10.0, 0.300, 6.6, 43.2),
])
def test_ardupilot_probability_timing(task_hz, period_s, disable_s, reenable_s):
    n_bad = bad_checks_to_disable()
    assert n_bad == 22
    ap = ArduPilotAirspeedHealth(task_hz=task_hz)
    onset = 10.0
    state = {"bad": True}

    def pitot(t):
        return 20.0 if t < onset or not state["bad"] else 2.0  # test ratio ~12 > 5

    steps = flight(pitot, 200.0)
    t_dis = feed(ap, steps, until=lambda c: not c.enabled)
    assert t_dis is not None and ap.bad_checks == n_bad
    # the first bad check comes at most one period after the onset
    d = t_dis - onset
    assert (n_bad - 1) * period_s - 1e-6 <= d <= n_bad * period_s + 1e-6
    assert d == pytest.approx(disable_s, abs=period_s)
    assert ap.events[-1].text.startswith("Airspeed sensor 1 failure. Disabling")
    # declared at the scheduler tick, at most one 20 ms step before the step that saw it
    assert ap.verdict().failed and ap.verdict().failed_at_s == pytest.approx(t_dis, abs=0.02)
    # good data from the next step on: re-enabled after n_good checks
    n_good = good_checks_to_reenable(ap.p)
    assert n_good == 144
    state["bad"] = False
    checks0 = ap.checks
    t_ok = feed(ap, steps, until=lambda c: c.enabled)
    assert t_ok is not None and ap.checks - checks0 == n_good
    r = t_ok - t_dis
    assert (n_good - 1) * period_s - 1e-6 <= r <= n_good * period_s + 0.03
    assert r == pytest.approx(reenable_s, abs=period_s + 0.1)
    assert ap.events[-1].text == "Airspeed sensor 1 now OK. Re-enabled"


def test_ardupilot_skips_a_zero_reading_as_the_source_does():
    def pitot(t):
        return wiggle(t) if t < 10 else 0.0

    ap = ArduPilotAirspeedHealth()
    feed(ap, flight(pitot, 60.0))
    assert ap.enabled and ap.p == pytest.approx(1.0) and not ap.verdict().failed
    ap = ArduPilotAirspeedHealth(skip_nonpositive=False)
    feed(ap, flight(pitot, 60.0))
    assert not ap.enabled and 6.3 <= ap.failed_at_s - 10.0 <= 6.6


def test_ardupilot_innovation_variance():
    ap = ArduPilotAirspeedHealth()
    s = PeerStep(t_s=0.0, pitot_tas_mps=24.0, ground_vel_ned_mps=(20.0, 0.0, 1.0),
                 wind_ned_mps=(0.0, 5.0, 0.3), wind_var=(0.5, 0.3, 0.1), eas2tas=1.05)
    innov, var = ap.innovation(s)
    a = (20.0, -5.0, 1.0)  # v - w, horizontal wind only
    norm = math.sqrt(sum(c * c for c in a))
    assert innov == pytest.approx(24.0 - norm)
    r_tas = (1.4 * 1.05) ** 2
    hph = ((a[0] / norm) ** 2 * (0.5 + 0.04) + (a[1] / norm) ** 2 * (0.3 + 0.04)
           + (a[2] / norm) ** 2 * 0.04)
    assert var == pytest.approx(r_tas + hph)
    # with a converged wind (0.1 m/s) a bad sample is one beyond ARSPD_WIND_GATE (5)
    # standard deviations: about 7.4 m/s of innovation
    s2 = PeerStep(t_s=0.0, pitot_tas_mps=20.0, ground_vel_ned_mps=(20.0, 0.0, 0.0),
                  wind_ned_mps=(0.0, 0.0, 0.0), wind_var=(0.01, 0.01, 0.01), eas2tas=1.05)
    _, var2 = ap.innovation(s2)
    assert var2 == pytest.approx(r_tas + 0.05)
    assert 5.0 * math.sqrt(var2) == pytest.approx(7.43, abs=0.01)


def test_ardupilot_wind_max_implausibility():
    def pitot(t):
        return wiggle(t) if t < 10 else 35.0

    ap = ArduPilotAirspeedHealth(wind_gate=1e9, wind_max_mps=10.0)
    feed(ap, flight(pitot, 30.0))
    assert not ap.enabled and 6.3 <= ap.failed_at_s - 10.0 <= 6.6
    ap = ArduPilotAirspeedHealth(wind_gate=1e9)  # ARSPD_WIND_MAX off (default)
    feed(ap, flight(pitot, 30.0))
    assert ap.enabled


# ------------------------------------------------------------------ PX4
def px4_ticks_to_fail(e: float, thr: float = 5.0, integ: float = 10.0, dt: float = 0.1) -> int:
    """Ticks until the innovation integral of a constant excess passes ASPD_FS_INTEG."""
    return math.floor(integ / (dt * (e - thr))) + 1


def test_px4_pitot_reading_zero_at_20mps():
    px = Px4AirspeedValidator()
    onset = 10.0
    feed(px, flight(lambda t: wiggle(t) if t < onset else 0.0, 20.0))
    v = px.verdict()
    assert v.failed and v.reason == "innovation"
    # failing from tick k (the 1st bad tick is tick 1), the check last passed at k - 1,
    # invalid once more than ASPD_FS_T_STOP = 1 s later: tick k - 1 + 11
    k = px4_ticks_to_fail(20.0)
    assert k == 7
    expect = (k - 1 + 11 - 1) * 0.1  # 1.6 s after the first bad tick
    d = v.failed_at_s - onset
    assert expect - 1e-6 <= d <= expect + 0.1 + 1e-6  # onset between ticks: up to 1.7 s
    assert d == pytest.approx(1.7, abs=0.11)  # peers.md: about 1.7 s
    assert px.events[0].text.startswith("Airspeed sensor failure detected. Return to launch")


def test_px4_ramp_detection_time():
    px = Px4AirspeedValidator()
    onset = 10.0
    feed(px, flight(lambda t: wiggle(t) if t < onset else 20.0 - 2.5 * (t - onset), 25.0))
    # e = 2.5 (t - t0) exceeds 5 m/s after 2 s; integral 1.25 (t - t0 - 2)^2 = 10 m
    # after 2.83 s more; then ASPD_FS_T_STOP = 1 s
    expect = 2.0 + math.sqrt(10.0 / 1.25) + 1.0
    assert px.verdict().reason == "innovation"
    assert px.failed_at_s - onset == pytest.approx(expect, abs=0.15)


def test_px4_stuck_and_missing():
    px = Px4AirspeedValidator()
    feed(px, flight(lambda t: wiggle(t) if t < 10 else 20.0, 20.0))
    assert px.verdict().reason == "data stuck"
    assert 2.0 < px.failed_at_s - 10.0 <= 2.1 + 1e-6  # identical value for more than 2 s
    px = Px4AirspeedValidator()
    feed(px, flight(lambda t: wiggle(t) if t < 10 else None, 20.0))
    assert px.verdict().reason == "data missing"
    # the last reading came at 9.9 s: more than 1 s later
    assert 0.9 < px.failed_at_s - 9.9 <= 1.1 + 1e-6
    px = Px4AirspeedValidator(data_stuck=False)
    feed(px, flight(lambda t: wiggle(t) if t < 10 else 20.0, 20.0))
    assert not px.verdict().failed


def test_px4_load_factor_confirms_at_once():
    def pitot(t):
        return wiggle(t) if t < 10 else 5.0 + 0.01 * math.sin(7 * t)

    k = px4_ticks_to_fail(15.0)
    assert k == 11
    px = Px4AirspeedValidator()  # ASPD_DO_CHECKS = 7: no load-factor check
    feed(px, flight(pitot, 20.0))
    assert px.failed_at_s - 10.0 == pytest.approx((k - 1 + 11 - 1) * 0.1, abs=0.11)
    px = Px4AirspeedValidator(load_factor=True, stall_mps=10.0)
    feed(px, flight(pitot, 20.0))
    # 1 g at 5 m/s with a 10 m/s stall speed: ratio -> 4 > 1.1 within 4 ticks, so the
    # innovation failure (tick 11) is confirmed without waiting for ASPD_FS_T_STOP
    assert px.verdict().reason == "innovation and load factor"
    assert px.failed_at_s - 10.0 == pytest.approx((k - 1) * 0.1, abs=0.11)


def test_px4_waits_for_the_wind_and_re_enables_only_when_allowed():
    def pitot(t):  # about 0 (not stuck) from 10 to 15 s
        return 0.1 + 0.05 * math.sin(7 * t) if 10.0 <= t < 15.0 else wiggle(t)

    px = Px4AirspeedValidator()
    feed(px, flight(pitot, 40.0, wind_from=7.0))  # wind ready at 12 s
    assert px.failed_at_s - 12.0 == pytest.approx(1.6, abs=0.11)
    assert px.verdict().failed  # ASPD_FS_T_START = -1: never re-enabled in flight
    px = Px4AirspeedValidator(clear_delay_s=2.0)
    feed(px, flight(pitot, 40.0))
    assert not px.verdict().failed and px.cleared_at_s - 15.0 == pytest.approx(2.0, abs=0.15)


# ------------------------------------------------------------------ real flight
PROFILE = load_profile("kinematic")


def _peers_on(buf: bytes, **kw):
    run = process_tlog(buf, PROFILE)
    checks = [ArduPilotAirspeedHealth(), ArduPilotAirspeedHealth(skip_nonpositive=False),
              Px4AirspeedValidator()]
    return run, run_peers(peer_steps_from_run(run, **kw), checks)


@pytest.fixture(scope="module")
def alfa() -> bytes:
    return ALFA.read_bytes()


@pytest.mark.parametrize("wind", ["estimator", "autopilot"])
def test_no_peer_failure_on_the_healthy_real_flight(alfa, wind):
    run, pr = _peers_on(alfa, wind=wind)
    assert len(run.results) > 1000
    assert all(v is None for v in pr.first_detection_s.values()), pr.events
    assert all(not v.failed for v in pr.verdicts.values())
    ap = pr.verdicts["ArduPilot#0"].detail
    assert ap["checks"] > 400 and ap["bad_checks"] == 0
    assert pr.verdicts["PX4"].detail["max_innovation_mps"] < 5.0


ONSETS = (35.0, 55.0, 75.0, 95.0)


@pytest.mark.parametrize("onset", ONSETS)
def test_peers_detect_a_drop_in_cruise(alfa, onset):
    out = io.BytesIO()
    st = rewrite_tlog(alfa, out, [f"pitot-drop@{onset:g}"])
    _, pr = _peers_on(out.getvalue())
    d = pr.first_detection_rel(st.t0_rx_s)
    print(f"pitot-drop@{onset:g}: detection after onset [s]: "
          + ", ".join(f"{k} {v - onset:.2f}" if v is not None else f"{k} never"
                      for k, v in d.items()))
    # PX4: 1.6-1.7 s on ideal data; the 10 Hz pitot and step clock add up to ~0.3 s
    assert 1.5 <= d["PX4"] - onset <= 2.5
    assert pr.verdicts["PX4"].reason == "innovation"
    # ArduPilot returns before judging a reading of exactly 0 m/s (AP_Airspeed_Health)
    assert d["ArduPilot#0"] is None and pr.verdicts["ArduPilot#0"].detail["bad_checks"] == 0
    # without that early return: 22 checks 300 ms apart (ArduPlane's 10 Hz task)
    assert 6.0 <= d["ArduPilot#1"] - onset <= 7.0


@pytest.mark.parametrize("onset", ONSETS)
def test_peers_detect_a_low_constant_in_cruise(alfa, onset):
    out = io.BytesIO()
    st = rewrite_tlog(alfa, out, [f"pitot-const@{onset:g}:2"])
    _, pr = _peers_on(out.getvalue())
    d = pr.first_detection_rel(st.t0_rx_s)
    print(f"pitot-const@{onset:g}:2: detection after onset [s]: "
          + ", ".join(f"{k} {v - onset:.2f}" if v is not None else f"{k} never"
                      for k, v in d.items()))
    # ArduPlane: 22 bad checks at 300 ms (peers.md measured 6.6 s in SITL)
    assert 6.0 <= d["ArduPilot#0"] - onset <= 7.0
    # PX4: the innovation integral (1.7 s) or, a constant being a stuck value, 2.1 s
    assert 1.5 <= d["PX4"] - onset <= 2.5
