"""The one MAVLink dialect module used everywhere (ardupilotmega, MAVLink 2)."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

import synthair_companion.mavlink  # noqa: F401  (sets MAVLINK20 before pymavlink loads)

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD


def new_parser(src_system: int = 255, src_component: int = 190) -> mavlink.MAVLink:
    """A parser/packer with robust parsing (bad frames become BAD_DATA, not exceptions)."""
    mav = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    mav.robust_parsing = True
    return mav


def frame_length(buf: bytes | bytearray | memoryview, pos: int) -> int | None:
    """Total length of the MAVLink frame starting at ``pos``, or None if no frame
    header (magic byte and length) starts there or the buffer is too short."""
    n = len(buf)
    if pos + 3 > n:
        return None
    magic = buf[pos]
    if magic == MAGIC_V2:
        total = buf[pos + 1] + 12 + (13 if buf[pos + 2] & 0x01 else 0)
    elif magic == MAGIC_V1:
        total = buf[pos + 1] + 8
    else:
        return None
    return total if pos + total <= n else None
