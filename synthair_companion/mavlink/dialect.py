"""The one MAVLink dialect module used everywhere (ardupilotmega, MAVLink 2)."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

import synthair_companion.mavlink  # noqa: F401  (sets MAVLINK20 before pymavlink loads)
from synthair_companion.mavlink.frame import MAGIC_V1, MAGIC_V2, frame_len

__all__ = ["MAGIC_V1", "MAGIC_V2", "frame_length", "mavlink", "new_parser"]


def new_parser(src_system: int = 255, src_component: int = 190) -> mavlink.MAVLink:
    """A parser/packer with robust parsing (bad frames become BAD_DATA, not exceptions)."""
    mav = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    mav.robust_parsing = True
    return mav


def frame_length(buf: bytes | bytearray | memoryview, pos: int) -> int | None:
    """Total length of the MAVLink frame starting at ``pos``, or None if no frame
    header (magic byte and length) starts there or the buffer is too short
    (``frame.frame_len``)."""
    total = frame_len(buf, pos, len(buf))
    return None if total < 0 else total
