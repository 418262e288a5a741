"""The closed loop inside a real ArduPilot (ArduPlane SITL, ../shared/sitl/ or
$SYNTHAIR_ARDUPILOT_SITL): ``synthair run`` on the autopilot's second serial port, the
shipped Lua script in the autopilot, the vehicle flown over MAVLink as a ground station
flies it. When the pitot fails, ArduPilot must fly on our airspeed; when it is restored
and our monitor clears it, on the pitot again.

Each test is one SITL flight at 8x real time (30-60 s of wall time). The truth is
SIM_STATE's velocity less the configured mean wind; ArduPilot's airspeeds (VFR_HUD,
AIRSPEED) are equivalent airspeeds, so the truth is compared as EAS (ISA density at the
vehicle's altitude).
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from pymavlink import mavutil
from sitl import HOME, Daemon, Sitl, circuit, isa_eas2tas, offset_ne

pytestmark = pytest.mark.usefixtures("arduplane")

SPEEDUP = 8
#: The speed-up while the synthetic sensor replaces the pitot. ArduPilot's deadlines are
#: real-time contracts (the scripting backend turns unhealthy 500 ms after its last
#: reading): at 8x they give the daemon and the loopback 62 ms of wall time, which a
#: shared two-core machine does not always keep (a CI run saw sensor 2 unhealthy once
#: in a 70 s hold); at 2x 250 ms.
REPLACEMENT_SPEEDUP = 2
#: What the autopilot needs besides its defaults: the scripting airspeed backend as the
#: second sensor, not in use until the script switches it in (tools/ardupilot/README.md).
#: ARMING_CHECK stays at its default (all checks): the configuration must arm.
SCRIPT_PARAMS = dict(ARSPD2_TYPE=20, ARSPD2_USE=0, SCR_ENABLE=1, LOG_DISARMED=0)
#: AIRSPEED.flags (AIRSPEED_SENSOR_FLAGS)
UNHEALTHY, USING = 1, 2
WARNINGS = re.compile(r"stall|overspeed|underspeed", re.IGNORECASE)


def _truth_eas(s: Sitl, t: float) -> float:
    """The true airspeed as EAS at the SIM_STATE sample nearest ``t``."""
    truth = s.rec.truth
    k = min(range(len(truth)), key=lambda i: abs(truth[i].t_s - t))
    return truth[k].airspeed_mps / isa_eas2tas(truth[k].alt_amsl_m)


def _vfr_error_rms(s: Sitl, t0: float, t1: float) -> float:
    """RMS of VFR_HUD.airspeed (what ArduPilot flies on) against the truth in [t0, t1]."""
    err = [v - _truth_eas(s, t) for t, v in s.rec.vfr_airspeed if t0 <= t <= t1]
    assert len(err) > 5 * (t1 - t0), "VFR_HUD missing"
    return float(np.sqrt(np.mean(np.square(err))))


def _first(items, t0: float, needle: str, comp: int | None = None) -> float | None:
    for t, c, _sev, text in items:
        if t >= t0 and needle in text and (comp is None or c == comp):
            return t
    return None


def _arm(s: Sitl) -> None:
    """Arm as a pilot would: wait for "ready to arm" (pre-arm checks pass, the EKF has a
    position), arm with every check on, and see the HEARTBEAT say armed. A refusal is
    retried: the checks are re-run at arming and may still fail once."""
    s.run_for(120, until=s.ready_to_arm)
    for _ in range(20):
        if s.arm(force=False) == 0 and s.run_for(3, until=lambda: s.armed):
            return
        s.run_for(2)
    arm_texts = [x[3] for x in s.rec.texts if x[3].startswith(("Arm", "PreArm"))]
    raise AssertionError(f"the vehicle did not arm (ready {s.ready_to_arm()}, EKF flags "
                         f"{s.ekf_flags:#x}): {arm_texts[-5:]}")


def _texts_since(s: Sitl, t0: float) -> str:
    """The autopilot's and the daemon's STATUSTEXTs since ``t0``, one per line, for an
    assertion message pytest does not shorten."""
    return "\n".join(f"{t:8.2f} {c:3d} {sev} {text}" for t, c, sev, text in s.rec.texts
                     if t >= t0)


def _primary_series(s: Sitl, sim_s: float, every_s: float = 2.0) -> list[tuple[float, float]]:
    """Fly ``sim_s`` seconds reading ARSPD_PRIMARY every ``every_s``."""
    out = []
    end = s.boot_s + sim_s
    while s.boot_s < end:
        s.run_for(every_s)
        out.append((s.boot_s, s.get_param("ARSPD_PRIMARY")))
    return out


def _not_using_synthetic(s: Sitl, t0: float, t1: float) -> list[tuple[float, int]]:
    """The AIRSPEED messages of the autopilot's sensor 2 in [t0, t1] that are unhealthy
    or not in use, as (time, flags); one (t0, -1) when there is none at all."""
    msgs = [(t, f) for t, c, i, _v, f in s.rec.airspeed_msgs
            if c == 1 and i == 1 and t0 <= t <= t1]
    if not msgs:
        return [(t0, -1)]
    return [(t, f) for t, f in msgs if not f & USING or f & UNHEALTHY]


def _blocked_pitot_replaced(s: Sitl, hold_s: float) -> dict[str, float]:
    """Block the pitot now (SIM_ARSPD_FAIL 2) for ``hold_s``, then restore it: the
    checks of issue 15 on the replacement, with the numbers for the messages. Flown at
    ``REPLACEMENT_SPEEDUP``, then at the speed-up before."""
    speedup = s.speedup
    s.set_speedup(REPLACEMENT_SPEEDUP)
    s.set_param("SIM_ARSPD_FAIL", 2)
    t_fail = s.boot_s  # the autopilot's echo: the blockage is in force from here
    s.run_for(3)
    t_det = _first(s.rec.texts, t_fail, "PITOT FAIL", comp=191)
    assert t_det is not None, f"no PITOT FAIL: {s.rec.texts[-10:]}"
    t_switch = _first(s.rec.texts, t_fail, "ARSPD_PRIMARY 0 -> 1", comp=1)
    assert t_switch is not None, "the script did not switch ARSPD_PRIMARY"
    primary = [(s.boot_s, s.get_param("ARSPD_PRIMARY"))]
    primary += _primary_series(s, hold_s - 3)
    t_restore = s.boot_s
    assert all(p == 1 for _, p in primary), primary  # not put back on the blocked pitot
    bad = _not_using_synthetic(s, t_switch + 1.0, t_restore)
    assert not bad, (f"sensor 2 not in use or unhealthy (t, flags): {bad[:20]}\n"
                     + _texts_since(s, t_fail))
    err = _vfr_error_rms(s, t_switch + 0.5, t_restore)
    s.set_param("SIM_ARSPD_FAIL", 0)
    s.run_for(20)
    t_clear = _first(s.rec.texts, t_restore, "PITOT OK", comp=191)
    t_back = _first(s.rec.texts, t_restore, "ARSPD_PRIMARY back to 0", comp=1)
    assert t_clear is not None and t_back is not None, s.rec.texts[-10:]
    assert s.get_param("ARSPD_PRIMARY") == 0
    assert s.get_param("ARSPD2_USE") == 0  # the synthetic sensor switched out again
    s.set_speedup(speedup)
    return dict(t_fail=t_fail, detect_s=t_det - t_fail, switch_s=t_switch - t_det,
                vfr_rms=err, t_restore=t_restore, clear_s=t_clear - t_restore,
                back_s=t_back - t_clear)


def _plane(tmp_path) -> Sitl:
    """The plane in 6 m/s of wind from 240 deg with turbulence, the script installed."""
    return Sitl(tmp_path, params=dict(SCRIPT_PARAMS, SIM_WIND_SPD=6, SIM_WIND_DIR=240,
                                      SIM_WIND_TURB=1),
                speedup=SPEEDUP, tlog=tmp_path / "gcs.tlog")


def test_plane_blocked_pitot_flies_on_the_synthetic_airspeed(tmp_path):
    s = _plane(tmp_path)
    with Daemon(tmp_path, s.daemon_port) as d, s:
        s.upload_mission(circuit(80))
        s.set_mode("AUTO")
        _arm(s)
        s.run_for(70)  # takeoff and the first legs
        assert s.rec.alt_rel_m[-1][1] > 60
        t_cruise = s.boot_s
        healthy_rms = _vfr_error_rms(s, t_cruise - 20, t_cruise)
        # held for 70 s: longer than ArduPilot's own disable / re-enable cycle (44-50 s)
        r = _blocked_pitot_replaced(s, hold_s=70)
        s.run_for(10)
        t_end = s.boot_s
        d.stop()
    print(f"healthy VFR_HUD {healthy_rms:.2f} m/s RMS; {r}")
    assert r["detect_s"] <= 0.5
    assert r["switch_s"] <= 1.0
    assert r["vfr_rms"] <= 1.5
    # cleared after 5 s healthy plus the recovery low-pass (6.4-10.6 s measured; #17
    # holds the monitor's recovery time), then the script gives the pitot back at once
    assert r["clear_s"] <= 15.0 and r["back_s"] <= 1.0
    # the mission went on: waypoints reached during the fault, altitude held, no warning
    reached = [t for t, c, _, x in s.rec.texts
               if c == 1 and "Reached waypoint" in x and r["t_fail"] <= t <= r["t_restore"]]
    assert len(reached) >= 2, reached
    alt = [a for t, a in s.rec.alt_rel_m if t_cruise <= t <= t_end]
    assert max(abs(a - 80.0) for a in alt) <= 15.0, (min(alt), max(alt))
    assert not [x for x in s.rec.texts if x[1] == 1 and WARNINGS.search(x[3])]
    assert "Traceback" not in d.log()


def test_plane_slow_drift_is_caught_before_4_mps(tmp_path):
    """SIM_ARSPD_RATIO stepped every second over 60 s: the pitot reads 0.6 %/s lower
    (about 0.13 m/s per second at cruise). Caught, and the synthetic sensor switched
    in, before the reading is 4 m/s wrong; given back when the pitot is restored.

    The drift starts in cruise after two laps of the circuit: the ``drift`` criterion
    judges once the ground course has swept 360 deg and it has learnt the residual's
    wander for 30 s, read 30 s late (monitors/drift.py; here from about 200 s after
    arming); failed at ``failed_gain`` times the suspect's threshold. Measured: failed
    22.1 s after the onset, 3.35 m/s wrong (the suspect's level alone: 18.2-19.0 s,
    2.7-2.8 m/s; docs/fault-detection.md)."""
    s = _plane(tmp_path)
    ratio0 = 1.99
    with Daemon(tmp_path, s.daemon_port) as d, s:
        s.upload_mission(circuit(80))
        s.set_mode("AUTO")
        _arm(s)
        s.run_for(200)
        t0 = s.boot_s
        err_at = []
        for k in range(1, 61):
            f = 1.0 - 0.006 * k  # the reading's factor
            s.set_param("SIM_ARSPD_RATIO", ratio0 / f**2)
            s.run_for(1)
            err_at.append((s.boot_s, (1.0 - f) * s.rec.truth[-1].airspeed_mps))
            if _first(s.rec.texts, t0, "ARSPD_PRIMARY 0 -> 1", comp=1) is not None:
                break
        t_det = _first(s.rec.texts, t0, "PITOT FAIL", comp=191)
        t_switch = _first(s.rec.texts, t0, "ARSPD_PRIMARY 0 -> 1", comp=1)
        s.set_param("SIM_ARSPD_RATIO", ratio0)
        t_restore = s.boot_s
        s.run_for(20)
        t_ok = _first(s.rec.texts, t_restore, "PITOT OK", comp=191)
        t_back = _first(s.rec.texts, t_restore, "ARSPD_PRIMARY back to 0", comp=1)
        d.stop()
    assert t_det is not None, f"drift not caught; reading {err_at[-1][1]:.1f} m/s low"
    wrong = max(e for t, e in err_at if t <= t_det)
    print(f"caught {t_det - t0:.1f} s after the onset, {wrong:.2f} m/s wrong; "
          f"switched {t_switch - t_det:.2f} s later")
    assert wrong < 4.0
    assert t_switch is not None and t_switch - t_det <= 1.0
    assert "PITOT FAIL drift" in " ".join(x[3] for x in s.rec.texts if x[1] == 191)
    # not re-admitted while the pitot was still wrong, given back once it was right
    assert _first(s.rec.texts, t0, "PITOT OK", comp=191) == t_ok
    assert t_ok is not None and t_ok - t_restore <= 15.0
    assert t_back is not None and t_back - t_ok <= 1.0
    assert "Traceback" not in d.log()


def _quadplane_mission(alt_m: float) -> list[tuple]:
    """VTOL takeoff, fixed-wing legs and a VTOL landing at home."""
    c = mavutil.mavlink
    lat0, lon0 = HOME[0], HOME[1]
    items = [(c.MAV_CMD_NAV_VTOL_TAKEOFF, lat0, lon0, 40, 0, 0, 0, 0)]
    for n, e in ((700, 0), (700, 600), (-400, 600), (-400, 0), (700, 0), (700, 600),
                 (-400, 600), (-400, 0)):
        lat, lon = offset_ne(lat0, lon0, n, e)
        items.append((c.MAV_CMD_NAV_WAYPOINT, lat, lon, alt_m, 0, 0, 0, 0))
    items.append((c.MAV_CMD_NAV_VTOL_LAND, lat0, lon0, 0, 0, 0, 0, 0))
    return items


def test_quadplane_every_phase_no_false_alarm_and_blocked_pitot_replaced(tmp_path):
    """VTOL takeoff, 30 s of hover (wind set after liftoff and changed while hovering),
    transition, forward flight with a pitot blockage, back-transition and landing."""
    s = Sitl(tmp_path, model="quadplane", params=dict(SCRIPT_PARAMS, SIM_WIND_SPD=0),
             speedup=SPEEDUP, tlog=tmp_path / "gcs.tlog")
    with Daemon(tmp_path, s.daemon_port, config="config/ardupilot-quadplane-sitl.toml") as d, s:
        s.upload_mission(_quadplane_mission(60))
        s.set_mode("AUTO")
        _arm(s)
        t_arm = s.boot_s
        lifted = s.run_for(30, until=lambda: bool(s.rec.alt_rel_m)
                           and s.rec.alt_rel_m[-1][1] > 3)
        assert lifted, (f"no VTOL takeoff: armed {s.armed}, mode {s.custom_mode}, altitude "
                        f"{s.rec.alt_rel_m[-3:]}, texts since arming:\n"
                        + _texts_since(s, t_arm - 5))
        s.run_for(max(0.0, t_arm + 10 - s.boot_s))  # climbing on, as a pilot would wait
        s.set_wind(4, 200, 0.5)
        s.run_for(6)
        # hover: QLOITER with the sticks centred, the wind changing meanwhile
        s.set_mode("QLOITER")
        for _ in range(30):
            s.mav.mav.rc_channels_override_send(1, 1, 1500, 1500, 1500, 1500, 0, 0, 0, 0)
            s.run_for(1)
        s.set_wind(6, 240, 0.5)
        for _ in range(15):
            s.mav.mav.rc_channels_override_send(1, 1, 1500, 1500, 1500, 1500, 0, 0, 0, 0)
            s.run_for(1)
        s.mav.mav.rc_channels_override_send(1, 1, 0, 0, 0, 0, 0, 0, 0, 0)
        t_hover_end = s.boot_s
        s.set_mode("AUTO")  # on to the legs: transition, forward flight
        s.run_for(80, until=lambda: _first(s.rec.texts, t_hover_end, "Transition done")
                  is not None)
        t_transition = _first(s.rec.texts, t_hover_end, "Transition done")
        assert t_transition is not None, ("no transition", s.rec.texts[-15:])
        s.run_for(40)
        t_fault_free = s.boot_s
        false_alarms = [x for x in s.rec.texts if x[1] == 191 and x[2] <= 4]
        assert not false_alarms, false_alarms  # no alarm in hover, transition, cruise
        r = _blocked_pitot_replaced(s, hold_s=40)
        # back-transition and landing on the restored pitot
        s.run_for(240, until=lambda: _first(s.rec.texts, r["t_restore"], "Land complete")
                  is not None or (s.rec.alt_rel_m[-1][1] < 0.5
                                  and _first(s.rec.texts, r["t_restore"], "VTOLLand")))
        t_end = s.boot_s
        d.stop()
    print(f"transition done {t_transition:.1f} s; {r}")
    assert r["detect_s"] <= 0.5 and r["switch_s"] <= 1.0 and r["vfr_rms"] <= 1.5
    late = [x for x in s.rec.texts
            if x[1] == 191 and x[2] <= 4 and x[0] > r["t_restore"] + r["clear_s"]]
    assert not late, late  # nothing after the fault cleared: back-transition, landing
    # the synthetic sensor is never fed while the daemon says its estimate is invalid
    aspd = s.rec.nvf.get("SYN_ASPD", [])
    assert aspd
    for t, c, i, _v, f in s.rec.airspeed_msgs:
        if c == 1 and i == 1 and not f & UNHEALTHY:
            last = [v for tt, v in aspd if t - 0.5 <= tt <= t]
            assert last and all(math.isfinite(v) for v in last), (t, last)
    assert t_end - t_fault_free > 60
