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
_NAN = math.nan
#: bit j of a row's key: column j is a number
_BITS = np.int64(1) << np.arange(len(_DECIMALS), dtype=np.int64)


def values(res: StepResult) -> tuple[float, ...]:
    """The numeric columns of ``row`` as floats (NaN: an empty field), which
    :class:`CsvWriter` writes as ``row`` does."""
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
    """The ``process`` CSV: byte for byte the text of ``row`` through csv.writer. Rows
    are kept in blocks of ``block_rows``; each row of a block is one ``%`` of a format
    string kept per pattern of empty fields and ``used`` text (one formatting call a
    row instead of one a field: docs/performance.md). ``flush`` writes what is pending;
    the daemon uses ``block_rows=1`` (each row is written at its step)."""

    def __init__(self, fh: IO[str], block_rows: int = 512, header: bool = True):
        self._fh = fh
        if header:  # (not when appending to a file that has it)
            csv.writer(fh, lineterminator="\n").writerow(COLUMNS)
        self.rows = 0
        self.block_rows = max(1, block_rows)
        self._values: list[tuple[float, ...]] = []
        self._codes: list[int] = []
        #: ``used`` text -> code, and the CSV field of each code (quoted as csv does)
        self._code_of: dict[tuple[str, ...], int] = {}
        self._fields: list[str] = []
        #: (key, code) -> the row's format string (``_new_format``)
        self._formats: dict[tuple[int, int], str] = {}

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
        # which fields of each row are numbers (the others are empty), as the bits of
        # one int: with the ``used`` field's code it names the row's format string
        keys = (np.isfinite(np.array(self._values, dtype=float)) @ _BITS).tolist()
        formats = self._formats
        text = []
        for vals, key, code in zip(self._values, keys, self._codes, strict=True):
            fmt = formats.get((key, code))
            if fmt is None:
                fmt = self._new_format(key, code)
            text.append(fmt % vals)
        self._fh.write("".join(text))
        self._values.clear()
        self._codes.clear()

    def _new_format(self, key: int, code: int) -> str:
        """The ``%`` format of a row: ``%.{d}f`` for a number, ``%.0s`` (nothing) for
        NaN, inf or None, then the ``used`` field."""
        fields = [f"%.{nd}f" if key >> j & 1 else "%.0s" for j, nd in enumerate(_DECIMALS)]
        fmt = ",".join(fields) + "," + self._fields[code].replace("%", "%%") + "\n"
        self._formats[(key, code)] = fmt
        return fmt

    def _new_code(self, used: tuple[str, ...]) -> int:
        # the field as csv.writer writes it inside a row (quoted if it must be; an
        # empty field alone on a row would be written "")
        buf = io.StringIO()
        csv.writer(buf, lineterminator="").writerow(("", "|".join(used)))
        code = len(self._fields)
        self._fields.append(buf.getvalue()[1:])
        self._code_of[used] = code
        return code

