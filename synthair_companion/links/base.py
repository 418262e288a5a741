"""The common link interface: state, counters, delivery of received messages and
per-link packing of what we send.

Every link delivers each received message as a :class:`Received`
``(rx_time_s, msg, raw, link, peer)``, where ``rx_time_s`` is the caller's injected
``clock()`` read once when the datagram or read chunk arrived (the edge may read the
clock; the numerical core never does). Delivery is synchronous from the event loop's
reader callback, to every listener added with :meth:`Link.add_listener` (lowest
latency: no task switch between the datagram and the estimator step), and also to any
``async for rx in link.messages()`` iterator (a bounded queue per iterator that drops
its oldest entry when full, counted in ``rx_dropped``).

Nothing here blocks the loop: sends never wait (a full send buffer drops the frame and
counts ``tx_dropped``), connects and reconnects run in background tasks.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import AsyncIterator, Callable, Hashable, Iterable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, NamedTuple

from synthair_companion.links.url import LinkUrl
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.mavlink.encode import MAV_COMP_ID_ONBOARD_COMPUTER, MavlinkPacker
from synthair_companion.mavlink.framing import FrameParser, LinkStats
from synthair_companion.mavlink.signing import SigningConfig

log = logging.getLogger("synthair.links")

#: A send buffer above this many bytes means the peer is not reading: drop instead of
#: queueing without bound (a few seconds of our output at 57600 baud).
DEFAULT_MAX_WRITE_BUFFER = 64 * 1024


class LinkState(StrEnum):
    IDLE = "idle"  #: created, not started
    CONNECTING = "connecting"  #: TCP client / serial: trying to connect or open
    LISTENING = "listening"  #: udpin/tcpin: bound, no live peer yet
    UP = "up"  #: can send and receive
    DOWN = "down"  #: lost; a reconnect is scheduled (TCP client, serial)
    CLOSED = "closed"  #: closed by us


class Received(NamedTuple):
    rx_time_s: float  #: clock() when the bytes arrived [s]
    msg: mavlink.MAVLink_message
    raw: bytes  #: the frame exactly as received (signature included)
    link: Link
    peer: Hashable  #: (host, port) for UDP/TCP, the device path for serial


Listener = Callable[[Received], None]
StateListener = Callable[["Link", LinkState, LinkState], None]


@dataclass(frozen=True)
class Backoff:
    """Reconnect delays: ``initial_s * factor**attempt``, at most ``max_s``.
    Defaults 0.5 s, x2, 10 s: 0.5, 1, 2, 4, 8, 10, 10, ... (reset after a connect)."""

    initial_s: float = 0.5
    factor: float = 2.0
    max_s: float = 10.0

    def delay(self, attempt: int) -> float:
        return min(self.max_s, self.initial_s * self.factor ** max(0, attempt))


class Link:
    """Base class of the MAVLink links (see :func:`synthair_companion.links.open_link`).

    Parameters (keyword):
      ``name``: for logs and the router (default: the URL).
      ``clock``: time source for ``rx_time_s`` and ``last_rx_time`` (default time.time).
      ``signing``: :class:`SigningConfig`, or None for no signing.
      ``src_system``/``src_component``: identity that :meth:`send_message` packs with
        (default 1/191; set the vehicle's system id with :meth:`set_source` once its
        HEARTBEAT is seen).
      ``on_message``: a first listener. ``on_state``: called ``(link, old, new)``.
      ``raw``: do not parse what is received (an MSP output port): bytes are counted.
      ``queue_size``: size of each ``messages()`` queue.
      ``backoff``: reconnect delays (TCP client, serial).
      ``max_write_buffer``: bytes queued for sending above which frames are dropped.
    """

    kind = "base"

    def __init__(
        self,
        url: LinkUrl,
        *,
        name: str | None = None,
        clock: Callable[[], float] = time.time,
        signing: SigningConfig | None = None,
        src_system: int = 1,
        src_component: int = MAV_COMP_ID_ONBOARD_COMPUTER,
        on_message: Listener | None = None,
        on_state: StateListener | None = None,
        raw: bool = False,
        queue_size: int = 1000,
        backoff: Backoff | None = None,
        max_write_buffer: int = DEFAULT_MAX_WRITE_BUFFER,
    ) -> None:
        self.url = url
        self.name = name or str(url)
        self.clock = clock
        self.signing = signing
        self.raw_mode = raw
        self.stats = LinkStats()
        self.state = LinkState.IDLE
        self.backoff = backoff or Backoff()
        self.max_write_buffer = int(max_write_buffer)
        self.packer = MavlinkPacker(
            src_system,
            src_component,
            secret_key=signing.key if (signing and signing.sign_outgoing) else None,
            link_id=signing.link_id if signing else 0,
            signing_clock=signing.clock if signing else None,
        )
        self._listeners: list[Listener] = [on_message] if on_message else []
        self._state_listeners: list[StateListener] = [on_state] if on_state else []
        self._queues: list[asyncio.Queue[Received | None]] = []
        self._queue_size = int(queue_size)
        self._stream_timestamps: dict = {}
        self._listener_errors = 0
        self._closing = False

    # --- life cycle ---------------------------------------------------------------

    async def start(self) -> None:
        """Open the link. Binding errors (udpin/tcpin port in use) raise ``OSError``;
        connecting links (tcp, serial) return at once and connect in the background."""
        raise NotImplementedError

    async def close(self) -> None:
        """Close the link and end every ``messages()`` iterator."""
        raise NotImplementedError

    async def __aenter__(self) -> Link:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # --- sending ------------------------------------------------------------------

    def send(self, frame: bytes) -> bool:
        """Send raw frame bytes as they are (no re-pack, e.g. a forwarded or replayed
        frame). Never blocks; returns False (counting ``tx_dropped``) when the frame
        could not be queued: link down, no peer yet, or the send buffer full."""
        if self.state not in (LinkState.UP, LinkState.LISTENING) or not self._write(frame):
            self.stats.tx_dropped += 1
            return False
        self.stats.tx_frames += 1
        self.stats.tx_bytes += len(frame)
        self.stats.last_tx_time = self.clock()
        return True

    def send_message(self, msg: mavlink.MAVLink_message) -> bool:
        """Pack ``msg`` with this link's packer (own seq, own signature) and send it."""
        return self.send(self.packer.pack(msg))

    def send_messages(self, msgs: Iterable[mavlink.MAVLink_message]) -> int:
        """Send several messages; returns how many were queued."""
        return sum(1 for m in msgs if self.send_message(m))

    def set_source(self, src_system: int, src_component: int | None = None) -> None:
        """Identity used by :meth:`send_message` (the vehicle's system id, our comp)."""
        self.packer.src_system = src_system
        if src_component is not None:
            self.packer.src_component = src_component

    def _write(self, frame: bytes) -> bool:
        raise NotImplementedError

    # --- receiving ----------------------------------------------------------------

    def add_listener(self, listener: Listener) -> None:
        self._listeners.append(listener)

    def remove_listener(self, listener: Listener) -> None:
        if listener in self._listeners:
            self._listeners.remove(listener)

    def add_state_listener(self, listener: StateListener) -> None:
        self._state_listeners.append(listener)

    async def messages(self) -> AsyncIterator[Received]:
        """Async iterator over received messages (ends when the link is closed)."""
        q: asyncio.Queue[Received | None] = asyncio.Queue(self._queue_size)
        self._queues.append(q)
        try:
            while True:
                item = await q.get()
                if item is None:
                    return
                yield item
        finally:
            if q in self._queues:
                self._queues.remove(q)

    def _new_parser(self) -> FrameParser:
        return FrameParser(self.stats, self.signing, self._stream_timestamps)

    def _receive(self, data: bytes, peer: Hashable, parser: FrameParser | None) -> None:
        """Bytes arrived from ``peer``: decode and deliver (called by the loop)."""
        if parser is None:  # raw mode
            self.stats.rx_bytes += len(data)
            return
        frames = parser.feed(data)
        if not frames:
            return
        t = self.clock()
        stats = self.stats
        stats.last_rx_time = t
        for msg, raw in frames:
            stats.rx_frames += 1
            rx = Received(t, msg, raw, self, peer)
            for listener in self._listeners:
                try:
                    listener(rx)
                except Exception:  # a bad listener must not kill the link
                    self._listener_errors += 1
                    if self._listener_errors <= 10:
                        log.exception("%s: listener failed", self.name)
            for q in self._queues:
                if q.full():
                    q.get_nowait()
                    stats.rx_dropped += 1
                q.put_nowait(rx)

    def _end_iterators(self) -> None:
        for q in list(self._queues):
            if q.full():
                q.get_nowait()
            q.put_nowait(None)

    # --- state --------------------------------------------------------------------

    def _set_state(self, new: LinkState, reason: str = "") -> None:
        old = self.state
        if new == old:
            return
        self.state = new
        level = logging.WARNING if new == LinkState.DOWN else logging.INFO
        log.log(level, "link %s: %s -> %s%s", self.name, old, new, f" ({reason})" if reason else "")
        for listener in self._state_listeners:
            try:
                listener(self, old, new)
            except Exception:
                log.exception("%s: state listener failed", self.name)

    @property
    def is_up(self) -> bool:
        return self.state == LinkState.UP

    def peers(self) -> list[Hashable]:
        """Peers we currently send to (UDP/TCP server: the live ones)."""
        return []

    def health(self) -> dict[str, Any]:
        """State and counters, JSON-ready (journald / Zenoh ``health``)."""
        return {
            "name": self.name,
            "url": str(self.url),
            "kind": self.kind,
            "state": str(self.state),
            "signing": self.signing is not None,
            "peers": [str(p) for p in self.peers()],
            **self.stats.as_dict(),
        }
