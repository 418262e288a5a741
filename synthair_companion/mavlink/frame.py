"""The MAVLink frame rules on a byte buffer: magic, length, message id, checksum.

Plain functions on integers and an indexable buffer of bytes (``bytes``, a numpy uint8
array): the tlog record loop (``tlog_kernel``) compiles them with numba or runs them as
they are, and ``dialect.frame_length`` calls them from Python. The rules are those of
the MAVLink serialization docs (https://mavlink.io/en/guide/serialization.html):

- v1: ``0xFE``, payload length, seq, sysid, compid, 8-bit message id, payload, 2-byte
  checksum: 8 bytes besides the payload;
- v2: ``0xFD``, payload length, incompat flags, compat flags, seq, sysid, compid, 24-bit
  little-endian message id, payload, checksum: 12 bytes besides the payload, 13 more
  when incompat flag 0x01 (signed) is set;
- the checksum is CRC-16/MCRF4XX (X.25 ``crc_accumulate``, seed 0xFFFF) over the frame
  after the magic byte up to the checksum, then the message's CRC extra byte; it is sent
  low byte first.
"""

from __future__ import annotations

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
#: incompat_flags bit of a signed v2 frame (13 signature bytes after the checksum)
IFLAG_SIGNED = 0x01


def frame_len(buf, fp: int, n: int) -> int:
    """Total length of the frame starting at ``buf[fp]`` (``n``: the buffer's length),
    or -1 if no frame header (magic byte and length) starts there or the buffer ends
    before the frame does."""
    if fp + 3 > n:
        return -1
    magic = int(buf[fp])
    if magic == MAGIC_V2:
        total = int(buf[fp + 1]) + (25 if int(buf[fp + 2]) & IFLAG_SIGNED else 12)
    elif magic == MAGIC_V1:
        total = int(buf[fp + 1]) + 8
    else:
        return -1
    return total if fp + total <= n else -1


def msg_id(buf, fp: int) -> int:
    """The message id of the (whole) frame at ``buf[fp]``."""
    if int(buf[fp]) == MAGIC_V2:
        return int(buf[fp + 7]) | (int(buf[fp + 8]) << 8) | (int(buf[fp + 9]) << 16)
    return int(buf[fp + 5])


def header_len(buf, fp: int) -> int:
    """Bytes before the payload of the frame at ``buf[fp]``."""
    return 10 if int(buf[fp]) == MAGIC_V2 else 6


def crc_accumulate(b: int, crc: int) -> int:
    """One byte into the checksum (the serialization docs' ``crc_accumulate``)."""
    tmp = (b ^ (crc & 0xFF)) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


#: ``crc_accumulate(b, crc) == (crc >> 8) ^ CRC_TABLE[(b ^ crc) & 0xFF]``: the step
#: depends on the low byte of ``b ^ crc`` only, besides the shift (one lookup a byte)
CRC_TABLE = tuple(crc_accumulate(b, 0) for b in range(256))


def crc_ok(buf, fp: int, crc_extra: int) -> bool:
    """Whether the checksum of the (whole) frame at ``buf[fp]`` is right for a message
    whose CRC extra is ``crc_extra``."""
    end = fp + header_len(buf, fp) + int(buf[fp + 1])  # the checksum's offset
    table = CRC_TABLE
    crc = 0xFFFF
    for b in buf[fp + 1 : end]:
        crc = (crc >> 8) ^ table[(crc ^ b) & 0xFF]
    crc = (crc >> 8) ^ table[(crc ^ crc_extra) & 0xFF]
    return crc == (int(buf[end]) | (int(buf[end + 1]) << 8))
