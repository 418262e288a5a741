"""``process`` output contract (design.md): one row per estimator step.

The contract columns come first, in this order; the extra columns after them are
documented in the README and may grow (never reorder the first thirteen).
"""

from __future__ import annotations

import csv
import math
from typing import IO

from synthair_companion.core.pipeline import StepResult

CONTRACT_COLUMNS = (
    "t_s", "airspeed_mps", "airspeed_sigma_mps", "airspeed_meas_mps",
    "wind_n_mps", "wind_e_mps", "wind_d_mps", "alpha_deg", "beta_deg",
    "pitot_fault", "gnss_fault", "accel_fault", "rpm_fault",
)
EXTRA_COLUMNS = (
    "t_sample_s",       # autopilot sample time on the epoch base (see core.samples)
    "valid",            # 0 while the filter is still converging (first 20 s)
    "pitot_residual_mps",
    "wind_var_n", "wind_var_e", "wind_var_d",
    "u_mps", "v_mps", "w_mps",
    "skew_deg", "pusher_rpm", "hover_rpm",
    "used",             # measurements fused at this step, '|' separated
)
COLUMNS = CONTRACT_COLUMNS + EXTRA_COLUMNS
FAULT_COLUMNS = ("pitot_fault", "gnss_fault", "accel_fault", "rpm_fault")


def _f(x: float | None, nd: int = 4) -> str:
    if x is None or not math.isfinite(x):
        return ""
    return f"{x:.{nd}f}"


def row(res: StepResult) -> list[str]:
    inp = res.inputs
    meas = res.pitot_tas_mps
    resid = (meas - res.airspeed_mps) if meas is not None else None
    return [
        f"{res.rx_s:.6f}",
        _f(res.airspeed_mps), _f(res.airspeed_sigma_mps), _f(meas),
        _f(res.wind_ned_mps[0]), _f(res.wind_ned_mps[1]), _f(res.wind_ned_mps[2]),
        _f(res.alpha_deg, 3), _f(res.beta_deg, 3),
        *(str(int(res.faults.get(c, 0))) for c in FAULT_COLUMNS),
        f"{res.t_s:.6f}",
        "1" if res.valid else "0",
        _f(resid),
        _f(res.wind_var[0], 6), _f(res.wind_var[1], 6), _f(res.wind_var[2], 6),
        _f(res.vel_body_mps[0]), _f(res.vel_body_mps[1]), _f(res.vel_body_mps[2]),
        _f(math.degrees(inp.skew_rad) if inp and inp.skew_rad is not None else None, 2),
        _f(inp.pusher_rpm if inp else None, 1),
        _f(inp.hover_rpm if inp else None, 1),
        "|".join(res.used),
    ]


# One %-format per row: the per-field f-strings and csv.writer of ``row`` cost
# 35-40 us a row, as much as the filter step itself (benchmarks/bench_core.py).
# Used when every float present is finite; anything else takes ``row``, which the
# tests hold this line identical to.
_LINE = (
    "%.6f,%.4f,%.4f,%s,%.4f,%.4f,%.4f,%.3f,%.3f,%d,%d,%d,%d,"
    "%.6f,%s,%s,%.6f,%.6f,%.6f,%.4f,%.4f,%.4f,%s,%s,%s,%s\n"
)
_CSV_SPECIAL = frozenset(',"\r\n')


def fast_line(res: StepResult) -> str | None:
    """The row as one CSV line, or None when a field needs the general path."""
    inp = res.inputs
    if inp is None:
        return None
    used = "|".join(res.used)
    if _CSV_SPECIAL.intersection(used):
        return None
    meas, skew = res.pitot_tas_mps, inp.skew_rad
    pusher, hover = inp.pusher_rpm, inp.hover_rpm
    wn, we, wd = res.wind_ned_mps
    vn, ve, vd = res.wind_var
    u, v, w = res.vel_body_mps
    a = res.airspeed_mps
    total = (res.rx_s + a + res.airspeed_sigma_mps + wn + we + wd + res.alpha_deg
             + res.beta_deg + res.t_s + vn + ve + vd + u + v + w)
    for x in (meas, skew, pusher, hover):
        if x is not None:
            total += x
    # A sum is finite only if every term is (an overflow just takes the slow path).
    if not math.isfinite(total):
        return None
    f = res.faults
    return _LINE % (
        res.rx_s, a, res.airspeed_sigma_mps, "" if meas is None else f"{meas:.4f}",
        wn, we, wd,
        res.alpha_deg, res.beta_deg,
        f.get("pitot_fault", 0), f.get("gnss_fault", 0),
        f.get("accel_fault", 0), f.get("rpm_fault", 0),
        res.t_s, "1" if res.valid else "0",
        "" if meas is None else f"{meas - a:.4f}",
        vn, ve, vd, u, v, w,
        "" if skew is None else f"{math.degrees(skew):.2f}",
        "" if pusher is None else f"{pusher:.1f}",
        "" if hover is None else f"{hover:.1f}", used,
    )


class CsvWriter:
    def __init__(self, fh: IO[str]):
        self._fh = fh
        self._w = csv.writer(fh, lineterminator="\n")
        self._w.writerow(COLUMNS)
        self.rows = 0

    def write(self, res: StepResult) -> None:
        line = fast_line(res)
        if line is None:
            self._w.writerow(row(res))
        else:
            self._fh.write(line)
        self.rows += 1
