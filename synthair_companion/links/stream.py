"""Byte-stream links: TCP client (``tcp:``), TCP server (``tcpin:``) and serial ports.

All reads are callbacks registered with the loop (asyncio protocols for TCP,
``loop.add_reader`` on the non-blocking file descriptor for serial), all writes are
non-blocking (bytes the OS does not take are kept, up to ``max_write_buffer``, and
written when the descriptor is writable). The TCP client and the serial port
reconnect/reopen with exponential backoff (:class:`~synthair_companion.links.base.Backoff`)
whenever they drop; the TCP server keeps listening and serves any number of clients.
"""

from __future__ import annotations

import asyncio
import errno
import os
from collections.abc import Hashable

from synthair_companion.links.base import Link, LinkState, log
from synthair_companion.mavlink.framing import FrameParser

#: How long a TCP connect may take before it counts as failed [s].
CONNECT_TIMEOUT_S = 5.0


class _StreamProto(asyncio.Protocol):
    """One TCP connection: its own parser; tells the link when it ends."""

    def __init__(self, link: Link, on_made, on_lost) -> None:
        self.link = link
        self.parser: FrameParser | None = None if link.raw_mode else link._new_parser()
        self.transport: asyncio.Transport | None = None
        self.peer: Hashable = None
        self._on_made = on_made
        self._on_lost = on_lost

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        peer = transport.get_extra_info("peername")
        self.peer = tuple(peer[:2]) if peer else None
        self._on_made(self)

    def data_received(self, data: bytes) -> None:
        self.link._receive(data, self.peer, self.parser)

    def eof_received(self) -> bool:
        return False  # close our side too

    def connection_lost(self, exc: Exception | None) -> None:
        self._on_lost(self, exc)

    def write(self, frame: bytes, limit: int) -> bool:
        t = self.transport
        if t is None or t.is_closing() or t.get_write_buffer_size() > limit:
            return False
        t.write(frame)
        return True


class _ReconnectingLink(Link):
    """A link that (re)connects in a background task with exponential backoff."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._task: asyncio.Task | None = None
        self._lost: asyncio.Event | None = None
        self._wake: asyncio.Event | None = None

    async def start(self) -> None:
        if self._task is not None:
            return
        self._closing = False
        self._lost = asyncio.Event()
        self._wake = asyncio.Event()
        self._set_state(LinkState.CONNECTING)
        self._task = asyncio.create_task(self._run(), name=f"link {self.name}")

    async def wait_up(self, timeout: float | None = None) -> bool:
        """Wait until the link is UP (True) or ``timeout`` passes (False)."""
        loop = asyncio.get_running_loop()
        end = None if timeout is None else loop.time() + timeout
        while self.state != LinkState.UP:
            if self._closing or (end is not None and loop.time() >= end):
                return False
            await asyncio.sleep(0.01)
        return True

    def reconnect_now(self) -> None:
        """Skip the current backoff delay (e.g. the user plugged the device back)."""
        if self._wake is not None:
            self._wake.set()

    async def _run(self) -> None:
        attempt = 0
        assert self._lost is not None and self._wake is not None
        while not self._closing:
            self._lost.clear()
            try:
                await self._connect()
            except (TimeoutError, OSError, ValueError) as exc:
                reason = f"{type(exc).__name__}: {exc}"
                if attempt == 0 or self.state != LinkState.DOWN:
                    log.warning("link %s: connect failed: %s", self.name, reason)
                self._set_state(LinkState.DOWN, reason)
            else:
                attempt = 0
                self.stats.connects += 1
                if self.stats.connects > 1:
                    self.stats.reconnects += 1
                self._set_state(LinkState.UP)
                await self._lost.wait()
                if self._closing:
                    break
                self.stats.disconnects += 1
                self._set_state(LinkState.DOWN, "connection lost")
            delay = self.backoff.delay(attempt)
            attempt += 1
            self._wake.clear()
            try:
                await asyncio.wait_for(self._wake.wait(), delay)
            except TimeoutError:
                pass

    async def _connect(self) -> None:
        raise NotImplementedError

    def _drop_connection(self) -> None:
        raise NotImplementedError

    def _mark_lost(self) -> None:
        if self._lost is not None:
            self._lost.set()

    async def close(self) -> None:
        self._closing = True
        self._drop_connection()
        self._mark_lost()
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except (asyncio.CancelledError, Exception):
                pass
            self._task = None
        self._set_state(LinkState.CLOSED)
        self._end_iterators()


class TcpClientLink(_ReconnectingLink):
    """``tcp:HOST:PORT``: connect, reconnect with backoff when the connection drops."""

    kind = "tcp"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._conn: _StreamProto | None = None

    async def _connect(self) -> None:
        loop = asyncio.get_running_loop()

        def made(proto: _StreamProto) -> None:
            self._conn = proto

        def lost(proto: _StreamProto, exc: Exception | None) -> None:
            if self._conn is proto:
                self._conn = None
            self._mark_lost()

        await asyncio.wait_for(
            loop.create_connection(
                lambda: _StreamProto(self, made, lost), self.url.host, self.url.port
            ),
            CONNECT_TIMEOUT_S,
        )

    def _drop_connection(self) -> None:
        if self._conn is not None and self._conn.transport is not None:
            self._conn.transport.close()
        self._conn = None

    def peers(self) -> list[Hashable]:
        return [self._conn.peer] if self._conn is not None else []

    def _write(self, frame: bytes) -> bool:
        return self._conn is not None and self._conn.write(frame, self.max_write_buffer)


class TcpServerLink(Link):
    """``tcpin:HOST:PORT``: listen; every client gets its own parser; sends go to all
    connected clients. LISTENING with no client, UP with at least one."""

    kind = "tcpin"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._server: asyncio.base_events.Server | None = None
        self._clients: list[_StreamProto] = []

    async def start(self) -> None:
        if self._server is not None:
            return
        loop = asyncio.get_running_loop()
        self._closing = False
        self._server = await loop.create_server(
            lambda: _StreamProto(self, self._made, self._lost),
            self.url.host or None,
            self.url.port,
            reuse_address=True,
        )
        self._set_state(LinkState.LISTENING, f"listening {self.local_address}")

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._server is None or not self._server.sockets:
            return None
        return self._server.sockets[0].getsockname()[:2]

    def _made(self, proto: _StreamProto) -> None:
        self._clients.append(proto)
        self.stats.connects += 1
        self._set_state(LinkState.UP, f"client {proto.peer}")

    def _lost(self, proto: _StreamProto, exc: Exception | None) -> None:
        if proto in self._clients:
            self._clients.remove(proto)
            self.stats.disconnects += 1
        if not self._clients and not self._closing:
            self._set_state(LinkState.LISTENING, "no client")

    def peers(self) -> list[Hashable]:
        return [c.peer for c in self._clients]

    def _write(self, frame: bytes) -> bool:
        sent = False
        for c in list(self._clients):
            sent = c.write(frame, self.max_write_buffer) or sent
        return sent

    async def close(self) -> None:
        self._closing = True
        for c in list(self._clients):
            if c.transport is not None:
                c.transport.close()
        self._clients.clear()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
            self._server = None
        self._set_state(LinkState.CLOSED)
        self._end_iterators()


class SerialLink(_ReconnectingLink):
    """``serial:DEVICE:BAUD``: pyserial opens and configures the port (in a worker
    thread: opening a device can stall); reads and writes then go straight to the
    non-blocking file descriptor from loop callbacks. Reopens with backoff after an
    error (device unplugged, EIO)."""

    kind = "serial"

    def __init__(self, *args, exclusive: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.exclusive = exclusive
        self._serial = None
        self._fd: int | None = None
        self._parser: FrameParser | None = None
        self._out = bytearray()
        self._writer_on = False

    async def _connect(self) -> None:
        try:
            import serial  # pyserial
        except ImportError as exc:  # pragma: no cover - dependency missing
            raise OSError(errno.ENOPKG, "pyserial is not installed") from exc

        def open_port():
            return serial.Serial(
                self.url.device,
                self.url.baud,
                timeout=0,
                write_timeout=0,
                exclusive=self.exclusive,
            )

        loop = asyncio.get_running_loop()
        try:
            ser = await loop.run_in_executor(None, open_port)
        except serial.SerialException as exc:
            raise OSError(getattr(exc, "errno", None) or errno.EIO, str(exc)) from exc
        fd = ser.fileno()
        os.set_blocking(fd, False)
        self._serial, self._fd = ser, fd
        self._parser = None if self.raw_mode else self._new_parser()
        self._out.clear()
        loop.add_reader(fd, self._on_readable)

    def _on_readable(self) -> None:
        fd = self._fd
        if fd is None:
            return
        try:
            data = os.read(fd, 4096)
        except BlockingIOError:
            return
        except OSError as exc:
            self._fail(exc)
            return
        if not data:
            self._fail(None)
            return
        self._receive(data, self.url.device, self._parser)

    def _on_writable(self) -> None:
        self._flush()

    def _flush(self) -> None:
        fd = self._fd
        if fd is None:
            return
        while self._out:
            try:
                n = os.write(fd, self._out)
            except BlockingIOError:
                break
            except OSError as exc:
                self._fail(exc)
                return
            del self._out[:n]
        loop = asyncio.get_running_loop()
        if self._out and not self._writer_on:
            loop.add_writer(fd, self._on_writable)
            self._writer_on = True
        elif not self._out and self._writer_on:
            loop.remove_writer(fd)
            self._writer_on = False

    def _write(self, frame: bytes) -> bool:
        if self._fd is None or len(self._out) + len(frame) > self.max_write_buffer:
            return False
        self._out += frame
        if len(self._out) == len(frame):  # nothing was pending: write now
            self._flush()
        return True

    def _fail(self, exc: Exception | None) -> None:
        log.warning("link %s: serial error: %s", self.name, exc or "device closed")
        self._drop_connection()
        self._mark_lost()

    def _drop_connection(self) -> None:
        fd, ser = self._fd, self._serial
        self._fd = self._serial = None
        if fd is not None:
            try:
                loop = asyncio.get_running_loop()
                loop.remove_reader(fd)
                if self._writer_on:
                    loop.remove_writer(fd)
            except RuntimeError:
                pass
        self._writer_on = False
        self._out.clear()
        if ser is not None:
            try:
                ser.close()
            except OSError:
                pass

    def peers(self) -> list[Hashable]:
        return [self.url.device] if self._fd is not None else []
