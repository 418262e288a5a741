"""asyncio MAVLink links opened from URLs (``udpin:``, ``udpout:``, ``tcp:``,
``tcpin:``, serial), with MAVLink2 signing, reconnects and a router for several links.

    link = open_link("udpin:127.0.0.1:14550", clock=time.time, on_message=handle)
    await link.start()
    link.send_message(msg)       # packed with the link's own seq (and signature)
    link.send(raw_frame)         # bytes as they are
    await link.close()

See :mod:`.base` for the interface, :mod:`.url` for the URL forms and
:mod:`synthair_companion.mavlink.signing` for the key file formats.
"""

from __future__ import annotations

from typing import Any

from synthair_companion.links.base import (
    Backoff,
    Link,
    LinkState,
    Listener,
    Received,
    StateListener,
)
from synthair_companion.links.router import Router
from synthair_companion.links.stream import SerialLink, TcpClientLink, TcpServerLink
from synthair_companion.links.udp import UdpInLink, UdpOutLink
from synthair_companion.links.url import LinkUrl, LinkUrlError, is_device_path, parse_link_url

_CLASSES: dict[str, type[Link]] = {
    "udpin": UdpInLink,
    "udpout": UdpOutLink,
    "tcp": TcpClientLink,
    "tcpin": TcpServerLink,
    "serial": SerialLink,
}


def open_link(url: str | LinkUrl, **kwargs: Any) -> Link:
    """Create (not start) the link for ``url``; keyword arguments as for
    :class:`Link` (``name``, ``clock``, ``signing``, ``src_system``, ``src_component``,
    ``on_message``, ``on_state``, ``raw``, ``queue_size``, ``backoff``,
    ``max_write_buffer``; ``peer_timeout_s`` for UDP). Raises :class:`LinkUrlError`."""
    parsed = parse_link_url(url) if isinstance(url, str) else url
    return _CLASSES[parsed.kind](parsed, **kwargs)


__all__ = [
    "Backoff",
    "Link",
    "LinkState",
    "LinkUrl",
    "LinkUrlError",
    "Listener",
    "Received",
    "Router",
    "SerialLink",
    "StateListener",
    "TcpClientLink",
    "TcpServerLink",
    "UdpInLink",
    "UdpOutLink",
    "open_link",
    "is_device_path",
    "parse_link_url",
]
