"""A fast decoder for the few message types the pipeline reads.

pymavlink's ``MAVLink.decode`` costs about 23 us a message here, which alone would cap
``process`` near 4,000 steps/s on a 25 Hz log (ten wanted messages per step). This
decoder uses pymavlink's own message definitions (struct layout, field order, CRC
extra) with the compiled CRC-16/MCRF4XX of ``fastcrc`` and light message objects with
the same attribute names, ``get_type()`` and ``get_header()``. Tests check that it
returns exactly pymavlink's field values on the shared logs.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import fastcrc
import numpy as np

from synthair_companion.mavlink.dialect import MAGIC_V1, MAGIC_V2, mavlink

_crc = fastcrc.crc16.mcrf4xx


@dataclass(frozen=True, slots=True)
class Header:
    msgId: int  # noqa: N815 (pymavlink's names)
    srcSystem: int  # noqa: N815
    srcComponent: int  # noqa: N815
    seq: int


class FastMessage:
    #: ``_hdr``: (msgId, srcSystem, srcComponent, seq); the Header object is built only
    #: when asked for (most messages never are: the decoder reads ``_hdr``).
    __slots__ = ("_hdr", "_header")
    _type = ""

    def get_type(self) -> str:
        return self._type

    def get_header(self) -> Header:
        try:
            return self._header
        except AttributeError:
            self._header = Header(*self._hdr)
            return self._header

    def get_msgId(self) -> int:  # noqa: N802 (pymavlink's name)
        return self._hdr[0]


def _str(b: bytes) -> str:
    return b.split(b"\x00", 1)[0].decode("utf-8", errors="replace")


class _Spec:
    __slots__ = ("cls", "unpacker", "size", "crc_extra", "extra", "reorder", "strings",
                 "build")

    def __init__(self, mcls):
        fieldnames = list(mcls.fieldnames)
        self.cls = type(
            f"Fast_{mcls.msgname}", (FastMessage,),
            {"__slots__": tuple(fieldnames), "_type": mcls.msgname},
        )
        self.unpacker = mcls.unpacker
        self.size = mcls.unpacker.size
        self.crc_extra = mcls.crc_extra
        self.extra = bytes((mcls.crc_extra,))
        order, lens = mcls.orders, mcls.lengths
        # wire position of each field (in field-name order) and its array length
        self.reorder = []
        for i in range(len(order)):
            o = order[i]
            tip = sum(lens[:o])
            self.reorder.append((fieldnames[i], tip, lens[o]))
        fmt = mcls.unpacker.format
        self.strings = {f for f, ch in zip(fieldnames, _field_chars(fmt, mcls), strict=False)
                        if ch == "s"}
        # A generated constructor: one attribute store per field, no loop at run time.
        lines = ["def build(t, hdr):", "    m = C()", "    m._hdr = hdr"]
        for name, tip, n in self.reorder:
            if name in self.strings:
                lines.append(f"    m.{name} = _str(t[{tip}])")
            elif n == 1:
                lines.append(f"    m.{name} = t[{tip}]")
            else:
                lines.append(f"    m.{name} = list(t[{tip}:{tip + n}])")
        lines.append("    return m")
        ns = {"C": self.cls, "_str": _str}
        exec("\n".join(lines), ns)  # noqa: S102 (source built from pymavlink's field names)
        self.build = ns["build"]


def _field_chars(fmt: str, mcls) -> list[str]:
    """The struct type character of each field, in field-name order."""
    chars = []
    i = 1 if fmt[0] in "<>!=@" else 0
    wire = []
    while i < len(fmt):
        j = i
        while fmt[j].isdigit():
            j += 1
        wire.append(fmt[j])
        i = j + 1
    # wire[k] is the k-th wire field's char
    return [wire[o] for o in mcls.orders] if len(wire) == len(mcls.orders) else chars


class FastDecoder:
    def __init__(self, msg_ids):
        self.specs: dict[int, _Spec] = {}
        for mid in msg_ids:
            mcls = mavlink.mavlink_map.get(mid)
            if mcls is not None:
                self.specs[mid] = _Spec(mcls)

    def decode(self, frame: bytes) -> FastMessage | None:
        """Decode one whole frame; None for a bad CRC, a bad length or an id we do not
        decode."""
        if frame[0] == MAGIC_V1:
            hlen = 6
            mlen, seq, sysid, compid, mid = frame[1], frame[2], frame[3], frame[4], frame[5]
        else:
            hlen = 10
            mlen, seq, sysid, compid = frame[1], frame[4], frame[5], frame[6]
            mid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        spec = self.specs.get(mid)
        if spec is None:
            return None
        end = hlen + mlen
        if len(frame) < end + 2:
            return None
        crc = frame[end] | (frame[end + 1] << 8)
        if _crc(frame[1:end] + spec.extra) != crc:
            return None
        payload = frame[hlen:end]
        if mlen < spec.size:  # MAVLink 2 trailing-zero truncation
            payload = bytes(payload) + bytes(spec.size - mlen)
        elif mlen > spec.size:
            payload = payload[: spec.size]
        try:
            t = spec.unpacker.unpack(payload)
        except struct.error:
            return None
        return spec.build(t, (mid, sysid, compid, seq))

    def decode_at(self, buf: bytes | bytearray, fp: int) -> FastMessage:
        """Decode the frame at ``buf[fp:]`` that ``tlog_kernel`` already validated (an id
        we decode, its length and CRC): what :meth:`decode` returns for it."""
        if buf[fp] == MAGIC_V1:
            hlen = 6
            mlen, seq, sysid, compid, mid = (buf[fp + 1], buf[fp + 2], buf[fp + 3],
                                             buf[fp + 4], buf[fp + 5])
        else:
            hlen = 10
            mlen, seq, sysid, compid = buf[fp + 1], buf[fp + 4], buf[fp + 5], buf[fp + 6]
            mid = buf[fp + 7] | (buf[fp + 8] << 8) | (buf[fp + 9] << 16)
        spec = self.specs[mid]
        start = fp + hlen
        if mlen < spec.size:  # MAVLink 2 trailing-zero truncation
            t = spec.unpacker.unpack(bytes(buf[start : start + mlen]) + bytes(spec.size - mlen))
        else:
            t = spec.unpacker.unpack_from(buf, start)
        return spec.build(t, (mid, sysid, compid, seq))


# ------------------------------------------------------------------ batch decoding
# The offline hot path decodes a whole log: there the cost per message matters more
# than anything else (ten wanted messages per 25 Hz step). ``BatchDecoder`` unpacks all
# the frames of one type at once with numpy and makes each message a tuple subclass:
# one allocation per message instead of an attribute store per field.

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

    @property
    def _hdr(self) -> tuple[int, int, int, int]:
        """(msgId, srcSystem, srcComponent, seq), as FastMessage has it."""
        return self._msgid, self[-3], self[-2], self[-1]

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
    """Decodes frames a compiled scan validated (``tlog_kernel``: id, length, CRC),
    many at once; the messages carry the values FastDecoder's would (tests hold it)."""

    def __init__(self, msg_ids):
        known = [mid for mid in msg_ids if mid in mavlink.mavlink_map]
        self.type_names = {mid: mavlink.mavlink_map[mid].msgname for mid in known}
        #: message id -> CRC extra (the compiled scan checks the CRC)
        self.crc_extras = {mid: mavlink.mavlink_map[mid].crc_extra for mid in known}
        self.layouts: dict[int, _Layout] = {}
        for mid in known:
            wire = _wire_fields(mavlink.mavlink_map[mid])
            if wire is not None:
                self.layouts[mid] = _Layout(mid, mavlink.mavlink_map[mid], wire)
        # message by message, for the types whose layout numpy cannot view
        self._single = FastDecoder([mid for mid in known if mid not in self.layouts])

    def decode(self, buf: bytes | bytearray, fp: np.ndarray, ids: np.ndarray) -> list:
        """The messages of the frames at ``buf[fp[i]]`` with ids ``ids[i]``, in order."""
        arr = np.frombuffer(buf, dtype=np.uint8)
        out: list = [None] * len(fp)
        for mid in np.unique(ids).tolist():
            sel = np.flatnonzero(ids == mid)
            layout = self.layouts.get(mid)
            if layout is not None:
                msgs = layout.unpack(arr, fp[sel])
            else:
                msgs = [self._single.decode_at(buf, p) for p in fp[sel].tolist()]
            for j, m in zip(sel.tolist(), msgs, strict=True):
                out[j] = m
        return out
