#!/usr/bin/env python3
"""Fly one ArduPlane SITL quadplane flight and record it: the ground station's tlog and
a truth CSV in the tlog's time base, for `synthair evaluate --truth` and `fit`.

    .venv/bin/python tools/ardupilot/fly_quadplane.py OUT_DIR [--wind 4 --from 60]
        [--change-to 6 --change-from 180] [--turbulence 1.5] [--forward-s 150]

VTOL takeoff (the wind set after liftoff: SITL's quadplane may not lift off in wind),
QLOITER hover with the sticks centred, the wind changed halfway through the hover,
AUTO: transition and a polygon at 80 m (legs of 700-900 m), QLOITER (back-transition
and hover), QLAND. Needs the SITL of tests/integration/sitl.py (../shared/sitl/ or
$SYNTHAIR_ARDUPILOT_SITL); about a minute of wall time at 8x.

Truth columns: t_s (the record time of the SIM_STATE it came from), tas_true_mps
(|v_ground - the configured mean wind|: SITL's turbulence is not in it), phase (ground
below 1 m; hover in Q modes and before the first "Transition done" below 8 m/s,
transition above it; forward after it at 15 m/s or more), in_air, wind_n, wind_e.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "integration"))
from pymavlink import mavutil  # noqa: E402
from sitl import HOME, Sitl, offset_ne  # noqa: E402

#: ArduPlane's VTOL modes: QSTABILIZE, QHOVER, QLOITER, QLAND, QRTL, QAUTOTUNE
Q_MODES = frozenset({17, 18, 19, 20, 21, 22})
#: the polygon (north, east from home [m]), flown twice
POLYGON = ((700, 300), (300, 1000), (-400, 600), (-150, -250))


def mission(alt_m: float = 80.0) -> list[tuple]:
    c = mavutil.mavlink
    lat0, lon0 = HOME[0], HOME[1]
    items = [(c.MAV_CMD_NAV_VTOL_TAKEOFF, lat0, lon0, 40, 0, 0, 0, 0)]
    for n, e in POLYGON * 2:
        lat, lon = offset_ne(lat0, lon0, n, e)
        items.append((c.MAV_CMD_NAV_WAYPOINT, lat, lon, alt_m, 0, 0, 0, 0))
    items.append((c.MAV_CMD_NAV_VTOL_LAND, lat0, lon0, 0, 0, 0, 0, 0))
    return items


def hover(s: Sitl, seconds: int) -> None:
    for _ in range(seconds):  # sticks centred, as a pilot holding QLOITER
        s.mav.mav.rc_channels_override_send(1, 1, 1500, 1500, 1500, 1500, 0, 0, 0, 0)
        s.run_for(1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path, help="directory for flight.tlog and flight.truth.csv")
    ap.add_argument("--wind", type=float, default=4.0, help="mean wind after liftoff [m/s]")
    ap.add_argument("--from", dest="wind_from", type=float, default=60.0,
                    help="where it blows from [deg]")
    ap.add_argument("--change-to", type=float, default=6.0,
                    help="the wind halfway through the hover [m/s]")
    ap.add_argument("--change-from", type=float, default=180.0)
    ap.add_argument("--turbulence", type=float, default=1.5, help="SIM_WIND_TURB")
    ap.add_argument("--hover-s", type=int, default=50)
    ap.add_argument("--forward-s", type=float, default=150.0)
    ap.add_argument("--instance", type=int, default=7, help="SITL -I (ports 5760 + 10 I)")
    args = ap.parse_args(argv)
    out = args.out.resolve()
    (out / "run").mkdir(parents=True, exist_ok=True)
    rows: list[tuple] = []
    forward = [False]
    s = Sitl(out / "run", model="quadplane", params=dict(SIM_WIND_SPD=0, ARMING_CHECK=0),
             speedup=8, instance=args.instance, script=None, tlog=out / "flight.tlog")

    def listen(m) -> None:
        if m.get_type() == "SIM_STATE":
            vn, ve = m.vn - s.wind_ned[0], m.ve - s.wind_ned[1]
            alt = s.rec.alt_rel_m[-1][1] if s.rec.alt_rel_m else 0.0
            tas = math.sqrt(vn * vn + ve * ve + m.vd * m.vd)
            if alt < 1.0:
                ph = "ground"
            elif s.custom_mode in Q_MODES or not forward[0]:
                ph = "hover" if tas < 8.0 else "transition"
            else:
                ph = "forward" if tas >= 15.0 else "transition"
            # the record time pymavlink's tlog gives this message (it stamps on receipt)
            rows.append((time.time(), tas, ph, int(alt >= 1.0), *s.wind_ned))
        elif m.get_type() == "STATUSTEXT" and "Transition done" in m.text:
            forward[0] = True

    s.on_message(listen)
    with s:
        s.upload_mission(mission())
        s.set_mode("AUTO")
        s.run_for(60, until=s.ready_to_arm)
        s.arm(force=True)
        if not s.run_for(30, until=lambda: bool(s.rec.alt_rel_m)
                         and s.rec.alt_rel_m[-1][1] > 3):
            raise SystemExit(f"no VTOL takeoff: {s.rec.texts[-5:]}")
        s.set_wind(args.wind, args.wind_from, args.turbulence)
        s.run_for(8)
        s.set_mode("QLOITER")
        hover(s, args.hover_s // 2)
        s.set_wind(args.change_to, args.change_from, args.turbulence)
        hover(s, args.hover_s - args.hover_s // 2)
        s.mav.mav.rc_channels_override_send(1, 1, 0, 0, 0, 0, 0, 0, 0, 0)
        s.set_mode("AUTO")
        s.run_for(60, until=lambda: forward[0])
        s.run_for(args.forward_s)
        forward[0] = False
        s.set_mode("QLOITER")
        hover(s, 25)
        s.set_mode("QLAND")
        s.run_for(90, until=lambda: s.rec.alt_rel_m[-1][1] < 0.5)
        s.run_for(5)
    with (out / "flight.truth.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "tas_true_mps", "phase", "in_air", "wind_n", "wind_e"])
        for r in rows:
            w.writerow([f"{r[0]:.3f}", f"{r[1]:.4f}", r[2], r[3], f"{r[4]:.3f}", f"{r[5]:.3f}"])
    counts = {p: sum(1 for r in rows if r[2] == p)
              for p in ("ground", "hover", "transition", "forward")}
    print(f"{out / 'flight.tlog'}: {len(rows)} truth rows at 25 Hz, {counts}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
