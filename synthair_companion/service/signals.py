"""SIGINT/SIGTERM as a stop request for the asyncio commands (run, replay, demo)."""

from __future__ import annotations

import asyncio
import contextlib
import signal
from collections.abc import Callable, Iterator

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def on_stop_signals(callback: Callable[[], None],
                    signals: tuple[int, ...] = STOP_SIGNALS) -> Iterator[None]:
    """Call ``callback`` on these signals while the block runs (inside a running loop).
    Where the loop cannot install handlers (not the main thread, other platforms) this
    does nothing and the default handlers stay."""
    loop = asyncio.get_running_loop()
    installed = []
    for s in signals:
        try:
            loop.add_signal_handler(s, callback)
            installed.append(s)
        except (NotImplementedError, RuntimeError, ValueError):
            pass
    try:
        yield
    finally:
        for s in installed:
            with contextlib.suppress(Exception):
                loop.remove_signal_handler(s)
