"""Several links at once: one handler for everything received, our messages sent on
every link (each with its own sequence numbers and signature), and optional raw
forwarding between links, e.g. a GCS mirror::

    router = Router([autopilot, gcs], on_message=core.handle)
    router.mirror("autopilot", "gcs")   # autopilot traffic to the GCS and back
    await router.start()
    router.send_message(encoder.heartbeat())   # on both links

Forwarded frames are sent byte for byte (the autopilot's own signature stays valid);
a frame is only forwarded from the link it arrived on to the routes' destinations,
never back to its source, so routes cannot loop through us.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Iterable
from typing import Any

from synthair_companion.links.base import Link, Listener, Received, log
from synthair_companion.mavlink.dialect import mavlink

RouteFilter = Callable[[Received], bool]


class Router:
    def __init__(self, links: Iterable[Link] = (), on_message: Listener | None = None) -> None:
        self.links: dict[str, Link] = {}
        self.on_message = on_message
        self._routes: dict[str, list[tuple[Link, RouteFilter | None]]] = {}
        self.forwarded: dict[tuple[str, str], int] = {}
        for link in links:
            self.add(link)

    def add(self, link: Link) -> Link:
        if link.name in self.links:
            raise ValueError(f"duplicate link name {link.name!r}")
        self.links[link.name] = link
        link.add_listener(self._on_received)
        return link

    def _get(self, link: str | Link) -> Link:
        if isinstance(link, Link):
            return link
        try:
            return self.links[link]
        except KeyError:
            raise KeyError(f"no link named {link!r}") from None

    def forward(
        self, src: str | Link, dst: str | Link, msg_filter: RouteFilter | None = None
    ) -> None:
        """Forward every frame received on ``src`` to ``dst`` (raw bytes), optionally
        only those for which ``msg_filter(rx)`` is true."""
        s, d = self._get(src), self._get(dst)
        if s is d:
            raise ValueError("cannot forward a link to itself")
        self._routes.setdefault(s.name, []).append((d, msg_filter))
        self.forwarded.setdefault((s.name, d.name), 0)

    def mirror(self, a: str | Link, b: str | Link) -> None:
        """Forward both ways between ``a`` and ``b`` (autopilot <-> GCS)."""
        self.forward(a, b)
        self.forward(b, a)

    def _on_received(self, rx: Received) -> None:
        if self.on_message is not None:
            self.on_message(rx)
        for dst, flt in self._routes.get(rx.link.name, ()):
            if flt is not None and not flt(rx):
                continue
            if dst.send(rx.raw):
                self.forwarded[(rx.link.name, dst.name)] += 1

    async def start(self) -> None:
        """Start every link (binding errors propagate, after closing the others)."""
        started: list[Link] = []
        try:
            for link in self.links.values():
                await link.start()
                started.append(link)
        except BaseException:
            for link in started:
                await link.close()
            raise

    async def close(self) -> None:
        results = await asyncio.gather(
            *(link.close() for link in self.links.values()), return_exceptions=True
        )
        for link, res in zip(self.links.values(), results, strict=True):
            if isinstance(res, Exception):
                log.warning("closing %s: %s", link.name, res)

    def _targets(self, to: Iterable[str | Link] | None) -> list[Link]:
        return list(self.links.values()) if to is None else [self._get(x) for x in to]

    def send_message(
        self, msg: mavlink.MAVLink_message, to: Iterable[str | Link] | None = None
    ) -> int:
        """Send one of our messages on every link (or those in ``to``); each link packs
        it with its own seq/signature. Returns the number of links that queued it."""
        return sum(1 for link in self._targets(to) if link.send_message(msg))

    def send_messages(
        self, msgs: Iterable[mavlink.MAVLink_message], to: Iterable[str | Link] | None = None
    ) -> int:
        targets = self._targets(to)
        n = 0
        for m in msgs:
            n += sum(1 for link in targets if link.send_message(m))
        return n

    def send(self, frame: bytes, to: Iterable[str | Link] | None = None) -> int:
        return sum(1 for link in self._targets(to) if link.send(frame))

    def set_source(self, src_system: int, src_component: int | None = None) -> None:
        for link in self.links.values():
            link.set_source(src_system, src_component)

    def health(self) -> dict[str, Any]:
        return {
            "links": [link.health() for link in self.links.values()],
            "forwarded": {f"{a}->{b}": n for (a, b), n in self.forwarded.items()},
        }
