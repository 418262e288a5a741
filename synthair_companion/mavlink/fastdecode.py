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

from synthair_companion.mavlink.dialect import MAGIC_V1, mavlink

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
