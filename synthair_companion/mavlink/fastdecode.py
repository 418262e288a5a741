"""A fast decoder for the message types the offline path reads.

pymavlink's ``MAVLink.decode`` costs about 23 us a message here, which alone would cap
``process`` near 4,000 steps/s on a 25 Hz log (ten wanted messages per step). The
offline path decodes a whole log: there the cost per message matters more than anything
else. ``BatchDecoder`` takes frames the record loop (``tlog_kernel``) has validated (id,
length, checksum), unpacks all the frames of one type at once with numpy, using
pymavlink's own message definitions (struct layout, field order), and makes each
message a tuple subclass with pymavlink's attribute names, ``get_type()`` and
``get_header()``: one allocation per message instead of an attribute store per field.
Tests check that it returns exactly pymavlink's field values on the shared logs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synthair_companion.mavlink.dialect import MAGIC_V2, mavlink, new_parser
from synthair_companion.mavlink.frame import frame_len


@dataclass(frozen=True, slots=True)
class Header:
    msgId: int  # noqa: N815 (pymavlink's names)
    srcSystem: int  # noqa: N815
    srcComponent: int  # noqa: N815
    seq: int


def _str(b: bytes) -> str:
    return b.split(b"\x00", 1)[0].decode("utf-8", errors="replace")


try:  # the C descriptor namedtuple's fields use (fast attribute reads from a tuple)
    from collections import _tuplegetter
except ImportError:  # pragma: no cover - other Python implementations
    from operator import itemgetter

    def _tuplegetter(index: int, doc: str | None) -> property:
        return property(itemgetter(index), doc=doc)

#: struct format character -> numpy dtype (little-endian wire order)
_NP_TYPES = {"B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4",
             "Q": "<u8", "q": "<i8", "f": "<f4", "d": "<f8"}
#: bytes kept after the payload in a gathered row: srcSystem, srcComponent, seq
_HDR_BYTES = 3


class TupleMessage(tuple):
    """A decoded message as a tuple: the fields in pymavlink's field-name order
    (arrays flattened), then srcSystem, srcComponent and seq. Subclasses per type
    name each field like pymavlink does (``_tuplegetter`` descriptors; properties for
    arrays, which read as lists, and for strings, which read as ``str``)."""

    __slots__ = ()
    _type = ""
    _msgid = -1

    def get_type(self) -> str:
        return self._type

    def get_msgId(self) -> int:  # noqa: N802 (pymavlink's name)
        return self._msgid

    def get_header(self) -> Header:
        return Header(self._msgid, self[-3], self[-2], self[-1])

    def get_srcSystem(self) -> int:  # noqa: N802 (pymavlink's name)
        return self[-3]

    def get_srcComponent(self) -> int:  # noqa: N802 (pymavlink's name)
        return self[-2]


def _wire_fields(mcls) -> list[tuple[str, int, int]] | None:
    """(struct character, count, byte offset) of each wire field, or None for a
    format this decoder does not handle (then the type is decoded message by message)."""
    fmt = mcls.unpacker.format
    i = 1 if fmt[0] in "<>!=@" else 0
    out, offset = [], 0
    while i < len(fmt):
        j = i
        while fmt[j].isdigit():
            j += 1
        count = int(fmt[i:j]) if j > i else 1
        ch = fmt[j]
        if ch != "s" and ch not in _NP_TYPES:
            return None
        out.append((ch, count, offset))
        offset += count * (1 if ch == "s" else np.dtype(_NP_TYPES[ch]).itemsize)
        i = j + 1
    if offset != mcls.unpacker.size or len(out) != len(mcls.orders):
        return None
    return out


def _array_property(index: int, n: int) -> property:
    return property(lambda self: list(self[index : index + n]))


def _string_property(index: int) -> property:
    return property(lambda self: _str(self[index]))


class _Layout:
    """One message type's row layout (payload, then the header bytes) as a numpy
    structured dtype, and its TupleMessage class."""

    __slots__ = ("size", "dtype", "cls")

    def __init__(self, mid: int, mcls, wire: list[tuple[str, int, int]]):
        self.size = mcls.unpacker.size
        names, formats, offsets = [], [], []
        attrs: dict[str, object] = {"__slots__": (), "_type": mcls.msgname, "_msgid": mid}
        for name, o in zip(mcls.fieldnames, mcls.orders, strict=True):
            ch, count, off = wire[o]
            index = len(names)
            if ch == "s":
                formats.append(f"S{count}")
                offsets.append(off)
                attrs[name] = _string_property(index)
            else:
                size = np.dtype(_NP_TYPES[ch]).itemsize
                formats.extend([_NP_TYPES[ch]] * count)
                offsets.extend(off + k * size for k in range(count))
                attrs[name] = (_tuplegetter(index, None) if count == 1
                               else _array_property(index, count))
            names.extend([f"f{k}" for k in range(index, len(formats))])
        for k in range(_HDR_BYTES):
            names.append(f"h{k}")
            formats.append("u1")
            offsets.append(self.size + k)
        self.dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets,
                               "itemsize": self.size + _HDR_BYTES})
        self.cls = type(f"Tuple_{mcls.msgname}", (TupleMessage,), attrs)

    def unpack(self, arr: np.ndarray, fp: np.ndarray) -> list[TupleMessage]:
        """The messages of the (validated) frames starting at ``arr[fp]``: the payload
        zero-padded to the full size (MAVLink 2 truncation) or cut to it (a longer
        payload from a newer dialect), as pymavlink's unpacker reads it."""
        n, size = len(fp), self.size
        v2 = arr[fp] == MAGIC_V2
        mlen = arr[fp + 1].astype(np.int64)
        cols = np.arange(size)
        src = (fp + np.where(v2, 10, 6))[:, None] + cols
        rows = np.zeros((n, size + _HDR_BYTES), dtype=np.uint8)
        rows[:, :size] = np.where(cols < mlen[:, None], arr.take(src, mode="clip"), 0)
        hdr = fp + np.where(v2, 4, 2)  # seq, srcSystem, srcComponent
        rows[:, size] = arr[hdr + 1]
        rows[:, size + 1] = arr[hdr + 2]
        rows[:, size + 2] = arr[hdr]
        new = tuple.__new__
        cls = self.cls
        return [new(cls, t) for t in rows.view(self.dtype).ravel().tolist()]


class BatchDecoder:
    """Decodes frames the record loop validated (``tlog_kernel``: id, length, CRC),
    many at once; the messages carry pymavlink's values (tests hold it). A type whose
    layout numpy cannot view (none in the ardupilotmega dialect) is decoded by pymavlink."""

    def __init__(self, msg_ids):
        known = [mid for mid in msg_ids if mid in mavlink.mavlink_map]
        self.type_names = {mid: mavlink.mavlink_map[mid].msgname for mid in known}
        self.layouts: dict[int, _Layout] = {}
        for mid in known:
            wire = _wire_fields(mavlink.mavlink_map[mid])
            if wire is not None:
                self.layouts[mid] = _Layout(mid, mavlink.mavlink_map[mid], wire)
        # message by message, for the types whose layout numpy cannot view
        self._mav = new_parser()

    def decode(self, buf: bytes | bytearray, fp: np.ndarray, ids: np.ndarray) -> list:
        """The messages of the frames at ``buf[fp[i]]`` with ids ``ids[i]``, in order."""
        arr = np.frombuffer(buf, dtype=np.uint8)
        out: list = [None] * len(fp)
        for mid in sorted(set(ids.tolist())):  # np.unique would import numpy.ma
            sel = np.flatnonzero(ids == mid)
            layout = self.layouts.get(mid)
            if layout is not None:
                msgs = layout.unpack(arr, fp[sel])
            else:
                decode, n = self._mav.decode, len(buf)
                msgs = [decode(bytearray(buf[p : p + frame_len(buf, p, n)]))
                        for p in fp[sel].tolist()]
            for j, m in zip(sel.tolist(), msgs, strict=True):
                out[j] = m
        return out
