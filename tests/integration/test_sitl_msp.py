"""The MSP output inside a real ArduPilot (ArduPlane SITL, ../shared/sitl/ or
$SYNTHAIR_ARDUPILOT_SITL): ``synthair run`` sends MSP2_SENSOR_AIRSPEED to the
autopilot's SERIAL2 (``SERIAL2_PROTOCOL 32``, a TCP port of the SITL that the daemon
reaches with ``msp_port = "tcp:127.0.0.1:PORT"``), where ``ARSPD2_TYPE 14`` (the MSP
airspeed backend) turns it into the autopilot's second airspeed sensor. While the plane
flies a circuit, ArduPilot's AIRSPEED for that sensor (id 1, from the autopilot) must
follow our SYN_ASPD within 0.3 m/s.

What is compared: the number ArduPilot decodes, ``sqrt(dp * ARSPD2_RATIO)`` (AIRSPEED.
airspeed, an EAS), times the ISA EAS2TAS at the vehicle's altitude, against SYN_ASPD (a
TAS). The daemon builds ``dp`` from SYN_ASPD / EAS2TAS (``outputs.msp_ratio`` =
ARSPD2_RATIO), so the TAS ArduPilot derives is our SYN_ASPD.

Time alignment: ArduPilot reads the sensor at 10 Hz, averages the frames received since
the last read and filters the pressure (``0.7 * previous + 0.3 * new``, about 0.23 s of
delay). Each AIRSPEED is compared with SYN_ASPD passed through the same read: every
sample within 0.3 m/s. As a cross-check without that model, the RMS against the latest
SYN_ASPD is within 0.3 m/s too. A read that found no frame is flagged UNHEALTHY by
ArduPilot (and reads 0.84 x the value); those are left out and counted: 0-4 % of the
reads at 5x real time, 4-24 % at 8x, where the daemon's wall-clock batching leaves gaps
of more than 0.1 simulated seconds between frames.

One SITL flight at 5x real time (about 20 s of wall time).
"""

from __future__ import annotations

import bisect
import math
import socket

import pytest
from sitl import Daemon, Sitl, circuit, isa_eas2tas

pytestmark = pytest.mark.usefixtures("arduplane")

SPEEDUP = 5
#: ARSPD2_RATIO, set in the autopilot and given to the daemon as msp_ratio.
RATIO = 2.0
#: The daemon's output rate [Hz]: twice ArduPilot's 10 Hz airspeed read, so that every
#: read finds a frame.
MSP_HZ = 20.0
#: The MSP sensor as the second airspeed sensor, not in use (ARSPD2_USE 0). Its own
#: offset calibration is skipped (ARSPD2_SKIP_CAL: nothing arrives before the estimate is
#: valid, and a failed calibration with offset 0 leaves the sensor UNHEALTHY). The SITL
#: pitot stays the primary; with ARSPD_SKIP_CAL too, its simulated offset is 0.
PARAMS = dict(SERIAL2_PROTOCOL=32, ARSPD2_TYPE=14, ARSPD2_USE=0,
              ARSPD2_RATIO=RATIO, ARSPD2_OFFSET=0, ARSPD2_SKIP_CAL=1, ARSPD_SKIP_CAL=1,
              ARSPD_OFFSET=0, SIM_ARSPD_OFS=0, ARMING_CHECK=0, LOG_DISARMED=0)
UNHEALTHY = 1  # AIRSPEED.flags
TOLERANCE_MPS = 0.3
CRUISE_S = 65.0
#: ArduPilot's airspeed read: period [s] and pressure filter (AP_Airspeed::read).
READ_S, KEEP = 0.1, 0.7


def _free_instance() -> int:
    """A SITL instance (-I) whose ports are free: ground station tcp 5760+10i, MSP tcp
    5762+10i (SITL's serial1 port, which the daemon link takes over), daemon udp 14560+10i."""
    for i in range(5, 40):
        try:
            for kind, port in ((socket.SOCK_STREAM, 5760 + 10 * i),
                               (socket.SOCK_STREAM, 5762 + 10 * i),
                               (socket.SOCK_DGRAM, 14560 + 10 * i)):
                with socket.socket(socket.AF_INET, kind) as s:
                    s.bind(("127.0.0.1", port))
        except OSError:
            continue
        return i
    raise RuntimeError("no free SITL instance")


def _ardupilot_read(syn: list[tuple[float, float]], t0: float, t1: float):
    """SYN_ASPD as ArduPilot's MSP sensor reads it: every READ_S the mean pressure of the
    frames since the last read, filtered; returns the read times and airspeeds. The phase
    of ArduPilot's reads is not known within READ_S: reads at the middle of each slot."""
    times, values = [], []
    p = None
    j = bisect.bisect_right([t for t, _ in syn], t0)
    k = t0 + READ_S / 2
    while k <= t1:
        dps = []
        while j < len(syn) and syn[j][0] <= k:
            dps.append(syn[j][1] ** 2 / RATIO)
            j += 1
        if dps:
            dp = sum(dps) / len(dps)
            p = dp if p is None else KEEP * p + (1.0 - KEEP) * dp
        if p is not None:
            times.append(k)
            values.append(math.sqrt(p * RATIO))
        k += READ_S
    return times, values


def test_msp_airspeed_follows_syn_aspd(tmp_path):
    inst = _free_instance()
    msp_port = 5762 + 10 * inst
    cfg = tmp_path / "service.toml"
    cfg.write_text(f'[outputs]\nmsp_port = "tcp:127.0.0.1:{msp_port}"\n'
                   f"msp_ratio = {RATIO}\nairspeed_hz = {MSP_HZ}\n")
    msp: list[tuple[float, float, int]] = []  # ArduPilot's AIRSPEED id 1: (t, v, flags)
    syn: list[tuple[float, float]] = []  # our SYN_ASPD as the autopilot forwards it

    with Daemon(tmp_path, 14560 + 10 * inst, config=str(cfg)) as daemon, \
            Sitl(tmp_path, params=PARAMS, instance=inst, speedup=SPEEDUP, script=None,
                 extra_serial={2: f"tcp:{msp_port}"}) as s:

        def on_message(m) -> None:
            t = m.get_type()
            if t == "AIRSPEED" and m.get_srcComponent() == 1 and m.id == 1:
                msp.append((s.boot_s, m.airspeed, m.flags))
            elif (t == "NAMED_VALUE_FLOAT" and m.get_srcComponent() == 191
                  and m.name == "SYN_ASPD" and math.isfinite(m.value)):
                syn.append((s.boot_s, m.value))

        s.on_message(on_message)
        assert s.get_param("ARSPD2_TYPE") == 14, "this ArduPilot has no MSP airspeed"
        assert s.get_param("ARSPD2_RATIO") == pytest.approx(RATIO)
        s.upload_mission(circuit(80))
        s.set_mode("AUTO")
        assert s.arm() == 0
        # takeoff, climb to 80 m, then on until the MSP sensor reads healthy: the estimate
        # is valid from a boot time that varies with the arming time and the load
        s.run_for(25)
        assert s.run_for(30, until=lambda: any(not f & UNHEALTHY for _, _, f in msp)), \
            f"no healthy MSP reading 55 s after arming; daemon log: {daemon.log()[-800:]}"
        t0 = s.boot_s
        s.run_for(CRUISE_S)
        t1 = s.boot_s
        truth = list(s.rec.truth)
        sent = daemon.log()

    window = [x for x in msp if t0 <= x[0] <= t1]
    assert window, f"no AIRSPEED of the MSP sensor from the autopilot; daemon log: {sent[-800:]}"
    healthy = [x for x in window if not x[2] & UNHEALTHY]
    assert healthy[-1][0] - healthy[0][0] >= 60.0, "under 60 s of healthy MSP readings"
    unhealthy = 1.0 - len(healthy) / len(window)
    assert unhealthy <= 0.15, f"{unhealthy:.0%} of ArduPilot's reads of the MSP sensor empty"
    mean_v = sum(v for _, v, _ in healthy) / len(healthy)
    assert mean_v > 15.0, f"not flying: mean MSP airspeed {mean_v:.1f} m/s"

    # ArduPilot's MSP airspeed is an EAS; the daemon sends SYN_ASPD / EAS2TAS: compared
    # as TAS (x the ISA factor at the vehicle's altitude)
    tt = [x.t_s for x in truth]
    healthy = [(t, v * isa_eas2tas(truth[max(0, bisect.bisect_right(tt, t) - 1)].alt_amsl_m),
                f) for t, v, f in healthy]
    rt, rv = _ardupilot_read(syn, t0 - 5.0, t1)
    err = [v - rv[bisect.bisect_right(rt, t) - 1] for t, v, _ in healthy]
    st = [t for t, _ in syn]
    raw = [v - syn[bisect.bisect_right(st, t) - 1][1] for t, v, _ in healthy]
    rms_raw = math.sqrt(sum(e * e for e in raw) / len(raw))
    tas = raw
    print(f"MSP sensor vs SYN_ASPD over {t1 - t0:.0f} s, {len(healthy)} readings "
          f"({unhealthy:.1%} empty), mean {mean_v:.1f} m/s: through ArduPilot's read "
          f"max {max(map(abs, err)):.3f} rms {math.sqrt(sum(e * e for e in err) / len(err)):.3f}"
          f", latest SYN_ASPD rms {rms_raw:.3f} max {max(map(abs, raw)):.3f}; as TAS "
          f"(x ISA EAS2TAS) mean {sum(tas) / len(tas):+.3f} m/s")
    worst = max(range(len(err)), key=lambda i: abs(err[i]))
    assert abs(err[worst]) <= TOLERANCE_MPS, (
        f"ArduPilot's MSP airspeed {healthy[worst][1]:.2f} m/s at {healthy[worst][0]:.1f} s, "
        f"SYN_ASPD through its read {healthy[worst][1] - err[worst]:.2f} m/s")
    assert rms_raw <= TOLERANCE_MPS
