"""Turning received bytes into MAVLink messages: one :class:`FrameParser` per byte
stream (a TCP connection, a serial port, one UDP peer), with the signing policy.

Framing is done here rather than by pymavlink's ``parse_buffer`` so that

- a damaged frame costs one byte of resynchronisation, not the whole length its
  (possibly corrupt) header claims: the next good frame is never swallowed;
- the signing decision knows whether the frame carried a signature: a frame with a
  *wrong* signature is always dropped (counted in ``bad_signature``), an unsigned one
  only when the link rejects unsigned frames (``unsigned_rejected``);
- a frame of an unknown message id (pymavlink decodes it without a CRC check) is only
  believed when the next byte, if already here, starts a frame.

Decoding pre-framed bytes is also faster than ``parse_buffer`` (integration_notes:
about 215k against 150k msg/s).
"""

from __future__ import annotations

import struct
from dataclasses import asdict, dataclass

from synthair_companion.mavlink.dialect import mavlink, new_parser
from synthair_companion.mavlink.frame import IFLAG_SIGNED, MAGIC_V1, MAGIC_V2, frame_len
from synthair_companion.mavlink.signing import SigningConfig, signing_timestamp


@dataclass
class LinkStats:
    """Counters of one link (all links expose the same set)."""

    rx_frames: int = 0  #: frames decoded and delivered
    rx_bytes: int = 0
    bad_frames: int = 0  #: damaged frames or runs of garbage (CRC, length, flags)
    skipped_bytes: int = 0  #: bytes stepped over while resynchronising
    bad_signature: int = 0  #: signed frames whose signature or timestamp was refused
    unsigned_rejected: int = 0  #: unsigned frames dropped by ``reject_unsigned``
    rx_dropped: int = 0  #: messages dropped because the ``messages()`` queue was full
    tx_frames: int = 0
    tx_bytes: int = 0
    tx_dropped: int = 0  #: frames not sent: link down, no peer, or send buffer full
    tx_errors: int = 0  #: send errors reported by the OS (e.g. ICMP port unreachable)
    connects: int = 0  #: successful connects/opens (TCP client, serial)
    reconnects: int = 0  #: connects after the first one
    disconnects: int = 0
    last_rx_time: float | None = None  #: clock() at the last delivered frame
    last_tx_time: float | None = None

    def as_dict(self) -> dict[str, float | int | None]:
        return asdict(self)


class FrameParser:
    """Incremental MAVLink v1/v2 frame decoder for one byte stream."""

    def __init__(
        self,
        stats: LinkStats,
        signing: SigningConfig | None = None,
        stream_timestamps: dict | None = None,
    ) -> None:
        """``stream_timestamps``: a dict shared by all parsers of one link, so a signed
        frame replayed from another UDP peer address is refused too."""
        self.stats = stats
        self._mav = new_parser()
        self._buf = bytearray()
        self._resyncing = False
        self._cur_signed = False
        self._signing = signing
        if signing is not None:
            s = self._mav.signing
            s.secret_key = signing.key
            s.timestamp = signing_timestamp(signing.clock())
            s.allow_unsigned_callback = self._allow_unsigned
            if stream_timestamps is not None:
                s.stream_timestamps = stream_timestamps

    def _allow_unsigned(self, _mav: mavlink.MAVLink, msg_id: int) -> bool:
        # pymavlink also asks this for a signed frame whose signature failed: never.
        if self._cur_signed:
            return False
        sig = self._signing
        assert sig is not None
        return (not sig.reject_unsigned) or msg_id in sig.unsigned_allowed

    def _bad(self) -> None:
        if not self._resyncing:
            self.stats.bad_frames += 1
            self._resyncing = True

    def feed(
        self, data: bytes | bytearray | memoryview
    ) -> list[tuple[mavlink.MAVLink_message, bytes]]:
        """Add received bytes; return the complete messages with their raw frames."""
        stats = self.stats
        stats.rx_bytes += len(data)
        buf = self._buf
        buf += data
        n = len(buf)
        pos = 0
        out: list[tuple[mavlink.MAVLink_message, bytes]] = []
        mav = self._mav
        while pos < n:
            c = buf[pos]
            if c != MAGIC_V2 and c != MAGIC_V1:
                a = buf.find(MAGIC_V2, pos)
                b = buf.find(MAGIC_V1, pos)
                nxt = min(x for x in (a, b, n) if x >= 0)
                stats.skipped_bytes += nxt - pos
                self._bad()
                pos = nxt
                continue
            flen = frame_len(buf, pos, n)
            if flen < 0:  # the rest of the header or of the frame is still to come
                break
            # incompat_flags we understand: signed only
            iflags = buf[pos + 2] if c == MAGIC_V2 else 0
            if iflags & ~IFLAG_SIGNED:
                stats.skipped_bytes += 1
                self._bad()
                pos += 1
                continue
            raw = bytes(buf[pos : pos + flen])
            self._cur_signed = bool(iflags & IFLAG_SIGNED)
            try:
                msg = mav.decode(bytearray(raw))
            except mavlink.MAVError as exc:
                if exc.message == "Invalid signature":
                    # intact frame (the CRC passed), just not trusted
                    if self._cur_signed:
                        stats.bad_signature += 1
                    else:
                        stats.unsigned_rejected += 1
                    self._resyncing = False
                    pos += flen
                    continue
                stats.skipped_bytes += 1
                self._bad()
                pos += 1
                continue
            except (struct.error, IndexError, ValueError, TypeError):
                stats.skipped_bytes += 1
                self._bad()
                pos += 1
                continue
            end = pos + flen
            if isinstance(msg, mavlink.MAVLink_unknown) and end < n:
                if buf[end] != MAGIC_V2 and buf[end] != MAGIC_V1:
                    # no CRC check for unknown ids: a false magic byte; resync
                    stats.skipped_bytes += 1
                    self._bad()
                    pos += 1
                    continue
            self._resyncing = False
            out.append((msg, raw))
            pos = end
        if pos:
            del buf[:pos]
        return out

    @property
    def buffered(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget a partial frame (the connection was reset)."""
        self._buf.clear()
        self._resyncing = False
