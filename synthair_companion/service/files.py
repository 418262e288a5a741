"""The files the service appends to (``run --record``, ``--events``): each line goes to
the kernel as it is written, and a full disk is survived.

An :class:`AppendFile` writes with ``os.write`` on an ``O_APPEND`` descriptor (no
buffer of ours to lose at a crash or a SIGTERM). A write that fails (ENOSPC, EIO, a
quota) keeps its unwritten bytes, up to :data:`MAX_PENDING_BYTES`, and retries them
before the next line, in order, so nothing written is lost while the disk recovers;
beyond that, lines are dropped and counted. Each spell of failure is reported once
(``on_error``), its recovery once (``on_recovered``), and the state is in
:meth:`AppendFile.health`. Nothing here raises: the service keeps flying.
"""

from __future__ import annotations

import errno
import os
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: Unwritten bytes kept for a retry while the disk is full (about 10 min of events, or
#: a few seconds of the record at 25 Hz).
MAX_PENDING_BYTES = 1 << 20


class AppendFile:
    """``path`` opened for appending (see the module doc); ``tell()`` is its size at
    open, so a writer knows whether the file is new."""

    def __init__(self, path: Path, on_error: Callable[[str], None] | None = None,
                 on_recovered: Callable[[str], None] | None = None) -> None:
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            self._size0 = os.fstat(self._fd).st_size
        except OSError:
            self._size0 = 0
        self._pending: deque[bytes] = deque()
        self._pending_bytes = 0
        self.dropped_lines = 0
        self.error: str | None = None
        self.errors = 0
        self._on_error = on_error
        self._on_recovered = on_recovered

    def tell(self) -> int:
        return self._size0

    def write(self, text: str) -> int:
        data = text.encode()
        if self._pending_bytes + len(data) > MAX_PENDING_BYTES:
            self.dropped_lines += text.count("\n") or 1
        else:
            self._pending.append(data)
            self._pending_bytes += len(data)
        self._drain()
        return len(text)

    def flush(self) -> None:
        self._drain()

    def _drain(self) -> None:
        while self._pending and self._fd >= 0:
            data = self._pending[0]
            try:
                n = os.write(self._fd, data)
            except OSError as exc:
                self._failed(exc)
                return
            self._pending_bytes -= n
            if n < len(data):
                self._pending[0] = data[n:]
            else:
                self._pending.popleft()
        if self.error is not None and not self._pending:
            was, self.error = self.error, None
            if self._on_recovered is not None:
                self._on_recovered(f"{self.path}: writing again after {was}")

    def _failed(self, exc: OSError) -> None:
        self.errors += 1
        if self.error is None:
            self.error = os.strerror(exc.errno) if exc.errno else str(exc)
            if self._on_error is not None:
                full = exc.errno in (errno.ENOSPC, errno.EDQUOT)
                self._on_error(f"{self.path}: {self.error}: "
                               + ("the disk is full; " if full else "")
                               + "lines kept to retry (up to "
                               f"{MAX_PENDING_BYTES >> 10} KiB), the service flies on")

    def health(self) -> dict[str, Any]:
        return {"path": str(self.path), "error": self.error, "write_errors": self.errors,
                "pending_bytes": self._pending_bytes, "dropped_lines": self.dropped_lines}

    def close(self) -> None:
        """Write what is pending if it can, then close; never raises."""
        self._drain()
        if self._pending_bytes and self._on_error is not None:
            self._on_error(f"{self.path}: closed with {self._pending_bytes} bytes unwritten "
                           f"({self.error})")
        if self._fd >= 0:
            try:
                os.close(self._fd)
            except OSError:
                pass
            self._fd = -1
