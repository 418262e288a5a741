"""``process`` output contract (design.md): one row per estimator step.

The contract columns come first, in this order; the extra columns after them are
documented in the README and may grow (never reorder the first thirteen).
"""

from __future__ import annotations

import csv
import io
import math
from typing import IO

import numpy as np

from synthair_companion.core.pipeline import StepResult
from synthair_companion.outputs.fixed_format import format_block, python_fixed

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


#: Decimals of each numeric column of a row (``row``), in order; the last column,
#: ``used``, is text.
_DECIMALS = (6, 4, 4, 4, 4, 4, 4, 3, 3, 0, 0, 0, 0, 6, 0, 4, 6, 6, 6, 4, 4, 4, 2, 1, 1)
_DECIMALS_ARRAY = np.array(_DECIMALS, dtype=np.int64)
_NAN = math.nan


def values(res: StepResult) -> tuple[float, ...]:
    """The numeric columns of ``row`` as floats (NaN: an empty field), for the
    compiled block formatter (fixed_format.py), which writes them as ``row`` does."""
    inp = res.inputs
    meas = res.pitot_tas_mps
    a = res.airspeed_mps
    wn, we, wd = res.wind_ned_mps
    vn, ve, vd = res.wind_var
    u, v, w = res.vel_body_mps
    f = res.faults
    if inp is not None:
        skew = inp.skew_rad
        pusher, hover = inp.pusher_rpm, inp.hover_rpm
        skew_deg = _NAN if skew is None else math.degrees(skew)
        pusher = _NAN if pusher is None else pusher
        hover = _NAN if hover is None else hover
    else:
        skew_deg = pusher = hover = _NAN
    if meas is None:
        meas = resid = _NAN
    else:
        resid = meas - a
    return (
        res.rx_s, a, res.airspeed_sigma_mps, meas, wn, we, wd, res.alpha_deg, res.beta_deg,
        f.get("pitot_fault", 0), f.get("gnss_fault", 0), f.get("accel_fault", 0),
        f.get("rpm_fault", 0), res.t_s, 1.0 if res.valid else 0.0, resid,
        vn, ve, vd, u, v, w, skew_deg, pusher, hover,
    )


class CsvWriter:
    """The ``process`` CSV: rows are kept in blocks of ``block_rows`` and each block is
    written by one compiled call (fixed_format.format_block: byte for byte the text of
    ``row`` through csv.writer; about 5 us a row, 2 us of it the formatting, instead of
    20-35). ``flush`` writes what is pending; the daemon uses ``block_rows=1`` (each
    row is written at its step)."""

    def __init__(self, fh: IO[str], block_rows: int = 512):
        self._fh = fh
        csv.writer(fh, lineterminator="\n").writerow(COLUMNS)
        self.rows = 0
        self.block_rows = max(1, block_rows)
        self._values: list[tuple[float, ...]] = []
        self._codes: list[int] = []
        #: ``used`` text -> code, and the CSV field of each code (quoted as csv does)
        self._code_of: dict[tuple[str, ...], int] = {}
        self._book = bytearray()
        self._offsets = [0]
        self._book_arrays: tuple[np.ndarray, np.ndarray] | None = None

    def write(self, res: StepResult) -> None:
        self._values.append(values(res))
        used = res.used
        code = self._code_of.get(used)
        if code is None:
            code = self._new_code(used)
        self._codes.append(code)
        self.rows += 1
        if len(self._codes) >= self.block_rows:
            self.flush()

    def flush(self) -> None:
        """Write the pending rows."""
        if not self._codes:
            return
        vals = np.array(self._values, dtype=float)
        codes = np.array(self._codes, dtype=np.int64)
        text = None
        if format_block is not None:
            if self._book_arrays is None:
                self._book_arrays = (np.frombuffer(bytes(self._book), dtype=np.uint8),
                                     np.array(self._offsets, dtype=np.int64))
            out = format_block(vals, _DECIMALS_ARRAY, codes, *self._book_arrays)
            if out.size:
                text = out.tobytes().decode("utf-8")
        if text is None:  # no numba, or a value beyond the compiled range
            text = "".join(self._python_line(v, c) for v, c in zip(self._values, self._codes,
                                                                    strict=True))
        self._fh.write(text)
        self._values.clear()
        self._codes.clear()

    def _python_line(self, vals: tuple[float, ...], code: int) -> str:
        fields = [python_fixed(float(x), nd) for x, nd in zip(vals, _DECIMALS, strict=True)]
        field = self._book[self._offsets[code]:self._offsets[code + 1]].decode("utf-8")
        return ",".join(fields) + "," + field + "\n"

    def _new_code(self, used: tuple[str, ...]) -> int:
        # the field as csv.writer writes it inside a row (quoted if it must be; an
        # empty field alone on a row would be written "")
        buf = io.StringIO()
        csv.writer(buf, lineterminator="").writerow(("", "|".join(used)))
        field = buf.getvalue()[1:].encode("utf-8")
        code = len(self._offsets) - 1
        self._book += field
        self._offsets.append(len(self._book))
        self._code_of[used] = code
        self._book_arrays = None
        return code

