"""UDP links on an asyncio ``DatagramProtocol`` (integration_notes: lost nothing at
50k msg/s offered), one :class:`FrameParser` per peer address so that a peer that
splits frames over datagrams cannot corrupt another peer's stream.

- ``udpin:HOST:PORT`` binds and replies to every peer heard within ``peer_timeout_s``
  (10 s; MAVProxy/mavutil reply to the last one only, which breaks with two
  autopilot-side senders). State LISTENING until a peer is heard, UP while one is live.
- ``udpout:HOST:PORT`` sends to one address from an ephemeral port (a connected
  socket, so only that address's replies are read). UP once the socket exists; an ICMP
  "port unreachable" (nobody listening yet) only counts ``tx_errors``.
"""

from __future__ import annotations

import asyncio
import os
import socket
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any

from synthair_companion.links.base import Link, LinkState
from synthair_companion.mavlink.framing import FrameParser

#: Socket buffer we ask for (bytes): a burst of a few hundred frames fits.
SOCKET_BUFFER = 1 << 20


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, link: _UdpLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        self.link.on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        self.link.stats.tx_errors += 1

    def connection_lost(self, exc: Exception | None) -> None:
        self.link._on_lost(exc)


def _tune(transport: asyncio.DatagramTransport) -> None:
    sock = transport.get_extra_info("socket")
    if sock is None:
        return
    for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, SOCKET_BUFFER)
        except OSError:
            pass


def kernel_drops(sock: socket.socket) -> int | None:
    """Datagrams the kernel dropped for ``sock`` because its receive buffer was full:
    the ``drops`` column (the 13th) of ``/proc/net/udp`` or ``udp6`` on the line of the
    socket's inode (Linux; SO_RXQ_OVFL gives the same count per datagram, which
    asyncio's datagram protocol cannot read). None where that file is not."""
    try:
        inode = str(os.fstat(sock.fileno()).st_ino)
    except OSError:
        return None
    for name in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(name) as fh:
                for line in fh:
                    f = line.split()
                    if len(f) >= 13 and f[9] == inode:
                        return int(f[12])
        except (OSError, ValueError):
            continue
    return None


@dataclass
class _Peer:
    parser: FrameParser | None
    last_rx: float


class _UdpLink(Link):
    def __init__(self, *args, peer_timeout_s: float = 10.0, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.peer_timeout_s = float(peer_timeout_s)
        self._transport: asyncio.DatagramTransport | None = None
        self._peers: dict[Hashable, _Peer] = {}

    def on_datagram(self, data: bytes, addr: tuple) -> None:
        """One datagram from ``addr``, called by the socket's protocol; public so that
        a latency trace can wrap it on the instance (``Daemon.enable_trace``)."""
        key = addr[:2]
        now = self.clock()
        peer = self._peers.get(key)
        if peer is None:
            peer = self._peers[key] = _Peer(None if self.raw_mode else self._new_parser(), now)
        peer.last_rx = now
        self._receive(data, key, peer.parser)

    def _on_lost(self, exc: Exception | None) -> None:
        if not self._closing:
            self._set_state(LinkState.DOWN, str(exc) if exc else "socket closed")

    async def close(self) -> None:
        self._closing = True
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        self._set_state(LinkState.CLOSED)
        self._end_iterators()

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._transport is None:
            return None
        return self._transport.get_extra_info("sockname")[:2]

    def _buffer_full(self) -> bool:
        assert self._transport is not None
        return self._transport.get_write_buffer_size() > self.max_write_buffer

    def kernel_drops(self) -> int | None:
        """Datagrams the kernel dropped before we read them (:func:`kernel_drops`)."""
        sock = self._transport.get_extra_info("socket") if self._transport else None
        return None if sock is None else kernel_drops(sock)

    def health(self) -> dict[str, Any]:
        return {**super().health(), "kernel_drops": self.kernel_drops()}


class UdpInLink(_UdpLink):
    """``udpin:HOST:PORT``: bind, read any peer, reply to the live peers."""

    kind = "udpin"

    async def start(self) -> None:
        if self._transport is not None:
            return
        loop = asyncio.get_running_loop()
        family = socket.AF_INET6 if ":" in self.url.host else socket.AF_INET
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Proto(self), local_addr=self.url.address, family=family
        )
        self._transport = transport
        _tune(transport)
        self._set_state(LinkState.LISTENING, f"bound {self.local_address}")

    def on_datagram(self, data: bytes, addr: tuple) -> None:
        super().on_datagram(data, addr)
        if self.state == LinkState.LISTENING:
            self._set_state(LinkState.UP, f"peer {addr[0]}:{addr[1]}")

    def peers(self) -> list[Hashable]:
        now = self.clock()
        live = []
        for addr, p in list(self._peers.items()):
            if now - p.last_rx <= self.peer_timeout_s:
                live.append(addr)
            elif now - p.last_rx > 6 * self.peer_timeout_s:
                del self._peers[addr]  # forget long-gone peers (and their parser)
        if not live and self.state == LinkState.UP:
            self._set_state(LinkState.LISTENING, f"no peer heard for {self.peer_timeout_s:.0f} s")
        return live

    def _write(self, frame: bytes) -> bool:
        if self._transport is None or self._buffer_full():
            return False
        peers = self.peers()
        for addr in peers:
            self._transport.sendto(frame, addr)
        return bool(peers)


class UdpOutLink(_UdpLink):
    """``udpout:HOST:PORT``: send to one address, read its replies."""

    kind = "udpout"

    async def start(self) -> None:
        if self._transport is not None:
            return
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Proto(self), remote_addr=self.url.address
        )
        self._transport = transport
        _tune(transport)
        self._set_state(LinkState.UP, f"to {self.url.host}:{self.url.port}")

    def peers(self) -> list[Hashable]:
        return [self.url.address]

    def _write(self, frame: bytes) -> bool:
        if self._transport is None or self._buffer_full():
            return False
        self._transport.sendto(frame)
        return True
