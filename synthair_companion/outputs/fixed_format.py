"""Fixed-point decimal formatting of CSV blocks, compiled (numba).

``format_block(values, decimals, codes, book, offsets)`` writes each row of
``values`` as ``'%.{d}f'`` fields (d = ``decimals[j]``, an empty field for NaN or inf)
separated by commas, then the text field ``book[offsets[c]:offsets[c + 1]]`` with
c = ``codes[i]``, then a newline. It is Python's own ``'%.{d}f' % x`` to the byte:

* the decimal is x * 10^d rounded to nearest, ties to even, *on the exact binary
  value of x* (Python's dtoa in mode 3). The product is split exactly into
  p + e = x * 10^d (Dekker's TwoProduct, 10^d being exact for d <= 22), so the
  rounding looks at the exact fraction (p - floor(p)) + e, never at a rounded one;
* a negative value that rounds to zero keeps its sign ("-0.0000"), as does -0.0.

Values whose scaled magnitude reaches ``SCALED_LIMIT`` (2^52 / 10^d: beyond it the
product's last bit is a whole unit) make the call return an empty array, and the
caller formats that block in Python. A ``process`` row costs about 15 us of
``%``-formatting in Python (26 fields of 0.4-0.7 us each) and about 2 us here.
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.compiled import njit

#: Dekker's splitter for float64: 2^27 + 1.
_SPLIT = 134217729.0
#: Largest |x| * 10^d handled (2^52: the product keeps a fractional bit).
SCALED_LIMIT = 4503599627370496.0
#: Bytes a field may take: sign, 16 integer digits, point, up to 22 decimals.
_FIELD_MAX = 40


def _put_fixed(x, nd, out, k):  # pragma: no cover - compiled (and tested as Python)
    """Write ``'%.{nd}f' % x`` at ``out[k:]``; return the new end, or -1 when x is
    out of range. NaN and inf write nothing (an empty CSV field)."""
    if not math.isfinite(x):
        return k
    neg = math.copysign(1.0, x) < 0.0
    a = -x if neg else x
    c = 10.0 ** nd
    p = a * c
    if p >= SCALED_LIMIT:
        return -1
    # TwoProduct: p + e == a * c exactly
    t = _SPLIT * a
    ah = t - (t - a)
    al = a - ah
    t = _SPLIT * c
    ch = t - (t - c)
    cl = c - ch
    e = ((ah * ch - p) + ah * cl + al * ch) + al * cl
    n = math.floor(p)
    d = p - n  # exact, in [0, 1)
    # the exact fraction is d + e with |e| <= ulp(p) / 2 <= 1/4: compare it with 1/2
    # without rounding (d - 1/2 is exact where it can be near -e: d in [1/4, 1])
    h = d - 0.5
    if h > -e or (h == -e and n % 2.0 == 1.0):
        n += 1.0
    ni = np.int64(n)
    if neg:
        out[k] = 45  # '-'
        k += 1
    # digits: at least one before the point, then nd after it
    m = 1
    q = ni // 10
    while q > 0:
        m += 1
        q //= 10
    if m < nd + 1:
        m = nd + 1
    width = m + 1 if nd > 0 else m
    j = k + width - 1
    for i in range(m):
        out[j] = 48 + ni % 10
        ni //= 10
        j -= 1
        if i == nd - 1:
            out[j] = 46  # '.'
            j -= 1
    return k + width


def _format_block(values, decimals, codes, book, offsets):  # pragma: no cover - compiled
    """The CSV text of a block of rows (see the module docstring) as bytes; empty if
    a value is out of range."""
    n, ncol = values.shape
    longest = 0
    for c in range(offsets.shape[0] - 1):
        longest = max(longest, offsets[c + 1] - offsets[c])
    out = np.empty(n * (ncol * (_FIELD_MAX + 1) + longest + 1), np.uint8)
    k = 0
    for i in range(n):
        for col in range(ncol):
            k = _put_fixed_c(values[i, col], decimals[col], out, k)
            if k < 0:
                return out[:0]
            out[k] = 44  # ','
            k += 1
        c = codes[i]
        for b in range(offsets[c], offsets[c + 1]):
            out[k] = book[b]
            k += 1
        out[k] = 10  # '\n'
        k += 1
    return out[:k]


if njit is not None:
    # called from compiled code only (compiled into format_block)
    _put_fixed_c = njit(cache=True, nogil=True)(_put_fixed)
    format_block = njit(cache=True, nogil=True)(_format_block)
else:  # pragma: no cover - without numba the caller formats in Python
    _put_fixed_c = _put_fixed
    format_block = None


def python_fixed(x: float, nd: int) -> str:
    """The reference: ``'%.{nd}f' % x``, empty for NaN and inf."""
    return f"{x:.{nd}f}" if math.isfinite(x) else ""
