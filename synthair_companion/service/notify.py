"""systemd service notifications without libsystemd (``sd_notify(3)`` protocol).

With ``Type=notify`` systemd passes an ``AF_UNIX`` datagram socket in
``$NOTIFY_SOCKET``: a file system path, or an abstract-namespace name when it starts
with ``@`` (the ``@`` stands for the leading NUL byte). A notification is one datagram
of newline-separated ``KEY=VALUE`` assignments:

- ``READY=1``: start-up finished (for us: links up and the autopilot seen);
- ``WATCHDOG=1``: keep-alive; with ``WatchdogSec=`` set, systemd passes the interval in
  ``$WATCHDOG_USEC`` (and ``$WATCHDOG_PID``) and restarts the service when no ping
  arrives within it. Ping at half the interval (sd_watchdog_enabled(3)), and only
  while the pipeline is advancing;
- ``STOPPING=1``: shutdown began;
- ``STATUS=...``: one line shown by ``systemctl status``;
- ``RELOADING=1``, ``ERRNO=``, ``MAINPID=``: see sd_notify(3).

Without ``$NOTIFY_SOCKET`` (run from a shell, in tests) everything is a no-op that
returns False. Sending never blocks and never raises: a notification that cannot be
delivered is dropped (as sd_notify does), counted in ``Notifier.errors``.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping


def _address(path: str) -> str | bytes:
    if path.startswith("@"):
        return b"\0" + path[1:].encode()
    return path


def watchdog_interval(env: Mapping[str, str] | None = None, pid: int | None = None) -> float | None:
    """The watchdog interval [s] from ``$WATCHDOG_USEC``, or None when the watchdog is
    off, the value is invalid, or ``$WATCHDOG_PID`` names another process
    (sd_watchdog_enabled(3)). Send ``WATCHDOG=1`` every ``interval / 2``."""
    env = os.environ if env is None else env
    usec = env.get("WATCHDOG_USEC")
    if not usec:
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    if value <= 0:
        return None
    wpid = env.get("WATCHDOG_PID")
    if wpid:
        try:
            if int(wpid) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            return None
    return value / 1e6


class Notifier:
    """Sends sd_notify datagrams to ``socket_path`` (default ``$NOTIFY_SOCKET``)."""

    def __init__(
        self, socket_path: str | None = None, env: Mapping[str, str] | None = None
    ) -> None:
        env = os.environ if env is None else env
        path = socket_path if socket_path is not None else env.get("NOTIFY_SOCKET", "")
        self.socket_path = path or None
        self.sent = 0
        self.errors = 0
        self._sock: socket.socket | None = None
        if self.socket_path and not (
            self.socket_path.startswith("/") or self.socket_path.startswith("@")
        ):
            # e.g. a "vsock:" address (systemd >= 254 in VMs): not supported here
            self.socket_path = None

    @property
    def enabled(self) -> bool:
        return self.socket_path is not None

    def notify(self, *assignments: str, **fields: str | int) -> bool:
        """Send ``assignments`` (``"READY=1"``) and ``fields`` (``STATUS="x"``) as one
        datagram. Returns True if it was handed to the socket."""
        if self.socket_path is None:
            return False
        lines = list(assignments) + [f"{k}={v}" for k, v in fields.items()]
        for line in lines:
            if "\n" in line or "=" not in line:
                raise ValueError(f"bad sd_notify assignment {line!r}")
        payload = "\n".join(lines).encode()
        try:
            if self._sock is None:
                sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                sock.setblocking(False)
                self._sock = sock
            self._sock.sendto(payload, _address(self.socket_path))
        except OSError:
            self.errors += 1
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        return self.notify("READY=1", *self._status(status))

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self, status: str | None = None) -> bool:
        return self.notify("STOPPING=1", *self._status(status))

    def reloading(self) -> bool:
        return self.notify("RELOADING=1")

    def status(self, text: str) -> bool:
        return self.notify(*self._status(text))

    @staticmethod
    def _status(text: str | None) -> list[str]:
        if text is None:
            return []
        return ["STATUS=" + " ".join(text.split())]  # one line

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> Notifier:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
