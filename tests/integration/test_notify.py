"""sd_notify datagrams reach a real AF_UNIX socket, path and abstract namespace."""

from __future__ import annotations

import os
import socket
import uuid

import pytest

from synthair_companion.service.notify import Notifier, watchdog_interval

pytestmark = pytest.mark.concurrent  # times nothing (conftest.py)


def _receiver(address):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(address)
    s.settimeout(2.0)
    return s


def _recv(s) -> str:
    return s.recv(4096).decode()


def test_path_socket_receives_ready_watchdog_status_stopping(tmp_path, monkeypatch):
    path = str(tmp_path / "notify.sock")
    rx = _receiver(path)
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    try:
        with Notifier() as n:
            assert n.enabled
            assert n.ready("links up, autopilot 1 seen")
            assert _recv(rx) == "READY=1\nSTATUS=links up, autopilot 1 seen"
            assert n.watchdog()
            assert _recv(rx) == "WATCHDOG=1"
            assert n.status("estimating\n10 Hz")
            assert _recv(rx) == "STATUS=estimating 10 Hz"  # kept on one line
            assert n.stopping()
            assert _recv(rx) == "STOPPING=1"
            assert n.notify("ERRNO=5", MAINPID=1234)
            assert _recv(rx) == "ERRNO=5\nMAINPID=1234"
            assert n.sent == 5 and n.errors == 0
            with pytest.raises(ValueError):
                n.notify("READY=1\nEVIL=1")
    finally:
        rx.close()


def test_abstract_namespace_socket(monkeypatch):
    name = f"synthair-test-{uuid.uuid4().hex}"
    rx = _receiver(b"\0" + name.encode())
    monkeypatch.setenv("NOTIFY_SOCKET", "@" + name)
    try:
        n = Notifier()
        assert n.ready()
        assert _recv(rx) == "READY=1"
        assert n.watchdog() and _recv(rx) == "WATCHDOG=1"
        assert n.stopping() and _recv(rx) == "STOPPING=1"
        n.close()
    finally:
        rx.close()


def test_no_socket_is_a_noop(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    n = Notifier()
    assert not n.enabled
    assert not n.ready() and not n.watchdog() and not n.stopping()
    assert Notifier(env={"NOTIFY_SOCKET": "vsock:2:1234"}).enabled is False


def test_unreachable_socket_never_raises(tmp_path):
    n = Notifier(str(tmp_path / "nobody-listens.sock"))
    assert n.enabled
    assert n.ready() is False and n.errors == 1


def test_watchdog_interval():
    assert watchdog_interval({}) is None
    assert watchdog_interval({"WATCHDOG_USEC": "30000000"}) == 30.0
    assert watchdog_interval({"WATCHDOG_USEC": "0"}) is None
    assert watchdog_interval({"WATCHDOG_USEC": "abc"}) is None
    env = {"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}
    assert watchdog_interval(env) == 2.0
    assert watchdog_interval({**env, "WATCHDOG_PID": str(os.getpid() + 1)}) is None
    assert watchdog_interval({**env, "WATCHDOG_PID": "x"}) is None
