"""MAVLink2 message signing: the key file and the per-link policy.

MAVLink2 signing (https://mavlink.io/en/guide/message_signing.html) appends a 13-byte
block to a frame: link id (1), a 48-bit timestamp in 10 us units since 2015-01-01 (6)
and the first 6 bytes of SHA-256(secret key + header + payload + CRC + link id +
timestamp). The secret key is 32 bytes shared by the autopilot, the GCS and us.

Key file formats (:func:`load_signing_key`), tried in this order:

1. exactly 32 bytes of binary: the key itself (``head -c 32 /dev/urandom > key``);
2. text (surrounding whitespace ignored) of 64 hex digits: the key in hex
   (``python -c "import secrets; print(secrets.token_hex(32))" > key``);
3. text in standard or URL-safe base64 that decodes to 32 bytes.

Anything else is refused with the reason. The passphrase that MAVProxy's
``signing setup PASSPHRASE`` and QGroundControl take is hashed into the key as
SHA-256(passphrase); to share such a key, write its hex:
``python -c "import hashlib,sys; print(hashlib.sha256(sys.argv[1].encode()).hexdigest())" PASS``.
The file should be readable only by the service user (mode 0600); a file readable by
others is accepted but flagged by :func:`key_file_warning`.
"""

from __future__ import annotations

import base64
import binascii
import os
import stat
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

#: Message ids accepted unsigned even when unsigned frames are rejected: RADIO_STATUS
#: (109), which SiK/RFD radios inject themselves and cannot sign (ArduPilot makes the
#: same exception).
DEFAULT_UNSIGNED_ALLOWED: frozenset[int] = frozenset({109})


#: MAVLink2 signing timestamps count 10 us units since 2015-01-01T00:00:00Z
#: (message_signing.html, "Timestamp").
SIGNING_EPOCH_S = 1420070400.0


def signing_timestamp(unix_s: float) -> int:
    """MAVLink2 signing timestamp (10 us units since 1 Jan 2015 GMT) for a Unix time."""
    return max(0, int((unix_s - SIGNING_EPOCH_S) * 100_000))


class SigningKeyError(ValueError):
    """The signing key file is missing or not in one of the accepted formats."""


def parse_signing_key(data: bytes) -> bytes:
    """The 32-byte key in ``data`` (raw, hex text or base64 text; see module doc)."""
    if len(data) == 32:
        return bytes(data)
    try:
        text = data.decode("ascii").strip()
    except UnicodeDecodeError as exc:
        raise SigningKeyError(
            f"binary key must be exactly 32 bytes, got {len(data)}"
        ) from exc
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    for decoder in (base64.b64decode, base64.urlsafe_b64decode):
        try:
            key = decoder(text.encode("ascii") + b"=" * (-len(text) % 4))
        except (binascii.Error, ValueError):
            continue
        if len(key) == 32:
            return key
    raise SigningKeyError(
        "key must be 32 raw bytes, 64 hex digits or base64 of 32 bytes "
        f"(got {len(data)} bytes)"
    )


def load_signing_key(path: str | os.PathLike[str]) -> bytes:
    """Read a MAVLink2 signing key file (see module doc for the formats)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{p}: {exc.strerror or exc}") from exc
    try:
        return parse_signing_key(data)
    except SigningKeyError as exc:
        raise SigningKeyError(f"{p}: {exc}") from None


def key_file_warning(path: str | os.PathLike[str]) -> str | None:
    """A warning if the key file can be read by group or others, else None."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None
    if mode & (stat.S_IRGRP | stat.S_IROTH):
        return f"{path}: signing key is readable by group/others (chmod 600)"
    return None


@dataclass(frozen=True)
class SigningConfig:
    """Signing policy of one link.

    - ``key``: the 32-byte secret.
    - ``link_id``: our link id in outgoing signatures (distinguishes our links' streams
      at the receiver; default 0).
    - ``sign_outgoing``: sign what we send (default True).
    - ``reject_unsigned``: drop incoming frames without a signature (default True;
      False accepts them, as an autopilot with signing not enforced does).
      Frames with a *wrong* signature, or a replayed/old timestamp, are always
      dropped. Message ids in ``unsigned_allowed`` pass unsigned anyway.
    - ``clock``: wall clock for signing timestamps (default ``time.time``). Incoming
      streams new to us are refused if their timestamp is more than 60 s behind it
      (MAVLink spec; a replayed capture of an old flight is refused).
    """

    key: bytes
    link_id: int = 0
    sign_outgoing: bool = True
    reject_unsigned: bool = True
    unsigned_allowed: frozenset[int] = DEFAULT_UNSIGNED_ALLOWED
    clock: Callable[[], float] = field(default=time.time, compare=False)

    def __post_init__(self) -> None:
        if len(self.key) != 32:
            raise SigningKeyError("MAVLink2 signing key must be 32 bytes")
        if not 0 <= self.link_id <= 255:
            raise SigningKeyError(f"link_id must be 0..255: {self.link_id}")

    @classmethod
    def from_file(cls, path: str | os.PathLike[str], **kwargs) -> SigningConfig:
        return cls(key=load_signing_key(path), **kwargs)
