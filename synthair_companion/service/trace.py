"""Latency instrumentation of the daemon's hot path (``Daemon.enable_trace``, for
``benchmarks/bench_latency.py``). Off by default: it costs a few clock reads per
message. All times are ``time.perf_counter_ns()`` (CLOCK_MONOTONIC).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field

from synthair_companion.links import Link


@dataclass
class Trace:
    """One entry per step that sent AIRSPEED:

    - ``datagram_ns``: entry of the UDP link's datagram callback for the datagram that
      carried the step's completing message (before its framing);
    - ``arrive_ns``: when that message reached our listener (after framing);
    - ``sent_ns``: right after the AIRSPEED datagram was handed to the kernel (its
      NAMED_VALUE_FLOATs follow it).
    """

    datagram_ns: list[int] = field(default_factory=list)
    arrive_ns: list[int] = field(default_factory=list)
    sent_ns: list[int] = field(default_factory=list)
    raw: list[bytes] = field(default_factory=list)
    #: entry time of the datagram being processed now
    edge_ns: int = 0


def stamp_datagrams(links: Iterable[Link], trace: Trace) -> None:
    """Stamp ``trace.edge_ns`` at the entry of each UDP link's datagram callback, by
    wrapping the link instance's ``on_datagram`` (the links' code is unchanged)."""
    for link in links:
        inner = getattr(link, "on_datagram", None)
        if inner is None:
            continue

        def stamped(data: bytes, addr: tuple, _inner=inner) -> None:
            trace.edge_ns = time.perf_counter_ns()
            _inner(data, addr)

        link.on_datagram = stamped  # type: ignore[attr-defined]
