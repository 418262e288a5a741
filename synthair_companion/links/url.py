"""Link URLs (the ``--mavlink URL`` and ``--to URL`` arguments).

- ``udpin:HOST:PORT`` (also ``udp:``): bind HOST:PORT, read from any peer, reply to
  the peers heard;
- ``udpout:HOST:PORT``: send to HOST:PORT (from an ephemeral port), read its replies;
- ``tcp:HOST:PORT``: TCP client, reconnects with backoff;
- ``tcpin:HOST:PORT``: TCP server, any number of clients;
- ``serial:DEVICE:BAUD``, ``DEVICE:BAUD``, ``DEVICE,BAUD`` or ``DEVICE``: a serial port
  (pyserial), baud default 115200.

A ``//`` after the scheme is accepted (``udpin://127.0.0.1:14550``, the MAVSDK
spelling), IPv6 hosts go in brackets (``udpin:[::1]:14550``), and an empty host means
all interfaces for ``udpin``/``tcpin`` (``udpin::14550``) and loopback otherwise.
Port 0 binds an ephemeral port (``udpin``/``tcpin``; read it from ``local_address``).
The prefixes follow pymavlink's ``mavutil`` (``udpin``/``udpout``/``tcp``/``tcpin``),
so the same strings work with MAVProxy.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Default serial speed when the URL has none: the usual companion-port setting
#: (ArduPilot ``SERIALn_BAUD`` 115 = 115200).
DEFAULT_BAUD = 115200

KINDS = ("udpin", "udpout", "tcp", "tcpin", "serial")


class LinkUrlError(ValueError):
    """A link URL that cannot be parsed; the message names the URL."""


@dataclass(frozen=True)
class LinkUrl:
    kind: str  #: one of KINDS
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    text: str = ""

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial:{self.device}:{self.baud}"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.kind}:{host}:{self.port}"

    @property
    def address(self) -> tuple[str, int]:
        return self.host, self.port


def _host_port(rest: str, url: str, default_host: str, bind: bool) -> tuple[str, int]:
    if rest.startswith("["):
        end = rest.find("]")
        if end < 0 or rest[end + 1 : end + 2] != ":":
            raise LinkUrlError(f"{url!r}: expected [IPV6]:PORT")
        host, port_s = rest[1:end], rest[end + 2 :]
    else:
        host, sep, port_s = rest.rpartition(":")
        if not sep:
            raise LinkUrlError(f"{url!r}: expected HOST:PORT")
        if ":" in host:
            raise LinkUrlError(f"{url!r}: put an IPv6 host in brackets, [::1]:PORT")
    try:
        port = int(port_s)
    except ValueError:
        raise LinkUrlError(f"{url!r}: port {port_s!r} is not a number") from None
    if not (0 if bind else 1) <= port < 65536:
        raise LinkUrlError(f"{url!r}: port {port} out of range 1-65535")
    return host or default_host, port


def _serial(rest: str, url: str) -> LinkUrl:
    device, baud_s = rest, ""
    for sep in (",", ":"):
        head, s, tail = rest.rpartition(sep)
        if s and tail.isdigit():
            device, baud_s = head, tail
            break
    if not device:
        raise LinkUrlError(f"{url!r}: missing serial device")
    baud = int(baud_s) if baud_s else DEFAULT_BAUD
    if baud <= 0:
        raise LinkUrlError(f"{url!r}: baud must be positive")
    return LinkUrl("serial", device=device, baud=baud, text=url)


def is_device_path(text: str) -> bool:
    """A serial device given by its path (``/dev/ttyS1``, ``COM3``), not a URL."""
    return text.startswith("/") or text.upper().startswith("COM")


def parse_link_url(url: str) -> LinkUrl:
    """Parse a link URL (see module doc); raises :class:`LinkUrlError`."""
    text = url.strip()
    if not text:
        raise LinkUrlError("empty link URL")
    scheme, sep, rest = text.partition(":")
    scheme = scheme.lower()
    if sep and rest.startswith("//"):
        rest = rest[2:]
    if scheme in ("udpin", "udp", "tcpin"):
        # an omitted host binds loopback: a wildcard is an explicit choice (issue 18)
        host, port = _host_port(rest, text, "127.0.0.1", bind=True)
        return LinkUrl("tcpin" if scheme == "tcpin" else "udpin", host, port, text=text)
    if scheme in ("udpout", "tcp"):
        host, port = _host_port(rest, text, "127.0.0.1", bind=False)
        return LinkUrl(scheme, host, port, text=text)
    if scheme == "serial":
        return _serial(rest, text)
    if is_device_path(text):
        return _serial(text, text)
    raise LinkUrlError(
        f"{url!r}: unknown link type (use udpin:, udpout:, tcp:, tcpin:, serial: or a device path)"
    )
