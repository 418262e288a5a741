"""A plain UDP socket read by a thread, for the tests that watch what a command sends
(``synthair replay``): arrival time (monotonic) and bytes of every datagram."""

from __future__ import annotations

import asyncio
import socket
import threading
import time


class Receiver:
    """A plain UDP socket read by a thread: arrival time (monotonic) and bytes."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.got: list[tuple[float, bytes]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self.got.append((time.monotonic(), data))

    async def settled(self, quiet_s: float = 0.1) -> int:
        """How many datagrams came, once none came for ``quiet_s`` (loopback UDP: a
        datagram sent is either in the socket's buffer or already read)."""
        n = -1
        while n != len(self.got):
            n = len(self.got)
            await asyncio.sleep(quiet_s)
        return n

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.sock.close()
