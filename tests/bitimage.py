"""Bit-exact images of result objects, for tests that hold two code paths equal
(compiled and Python, parallel and serial): floats by their bits, NaN equal to NaN."""

from __future__ import annotations

import dataclasses
import math
import operator

import numpy as np


def rep(x):
    """A comparable image of any result object: floats by their bits (NaN equal).

    A dataclass instance -> (type name, (field, image)...); a dict -> its sorted
    (key, image) items; a list or tuple -> the images; an ndarray -> its list's image;
    a float -> "nan" or float.hex; anything else -> itself. How to image a value is
    decided once per type (the tests image millions of values: most of their time)."""
    f = _CACHE.get(type(x))
    if f is None:
        f = _CACHE[type(x)] = _rep_for(type(x))
    return f(x)


def _rep_float(x):
    return "nan" if math.isnan(x) else x.hex()


#: The types whose image is the value itself (most leaves: a shortcut).
_SAME = frozenset((int, bool, str, bytes, type(None)))


def _reps(values) -> list:
    """[rep(v) for v in values], floats and plain leaves without the call."""
    out = []
    for v in values:
        t = type(v)
        if t is float:
            out.append("nan" if v != v else v.hex())
        elif t in _SAME:
            out.append(v)
        else:
            out.append(rep(v))
    return out


def _rep_for(t: type):
    """The image function of the instances of ``t``, by the checks (in their order) of
    ``rep``'s docstring."""
    if t in _SAME:
        return lambda x: x
    if dataclasses.is_dataclass(t):  # an instance's type (a dataclass *type* is a value)
        name, fields = t.__name__, tuple(f.name for f in dataclasses.fields(t))
        if not fields:
            return lambda x: (name,)
        get = operator.attrgetter(*fields)

        def rep_dataclass(x):
            vals = get(x)
            return (name,) + tuple(zip(fields, _reps(vals if len(fields) > 1 else (vals,)),
                                       strict=True))

        return rep_dataclass
    if issubclass(t, dict):
        return lambda x: tuple(sorted(zip(x.keys(), _reps(x.values()), strict=True)))
    if issubclass(t, list | tuple):
        return lambda x: tuple(_reps(x))
    if issubclass(t, np.ndarray):
        return lambda x: rep(x.tolist())
    if issubclass(t, float):
        return _rep_float
    return lambda x: x


_CACHE: dict[type, object] = {}
