"""The service's appended files (service/files.py): a full disk is reported once, the
lines are kept and written when it recovers, in order, and nothing raises."""

from __future__ import annotations

import errno
import os

import pytest

from synthair_companion.service import files
from synthair_companion.service.files import AppendFile


def test_a_full_disk_is_reported_once_and_the_lines_written_when_it_recovers(
        tmp_path, monkeypatch):
    said, back = [], []
    p = tmp_path / "e.jsonl"
    p.write_text("earlier\n")
    f = AppendFile(p, said.append, back.append)
    assert f.tell() == len("earlier\n")
    f.write("one\n")
    real_write = os.write
    full = True

    def write(fd, data):
        if full:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write(fd, data[:3])  # and a short write when it works again

    monkeypatch.setattr(files.os, "write", write)
    for k in range(5):
        f.write(f"line {k}\n")
    assert len(said) == 1 and "No space left on device" in said[0] and "full" in said[0]
    assert f.health()["error"] and f.health()["pending_bytes"] == 5 * len("line 0\n")
    full = False
    f.write("after\n")
    assert back and f.health()["error"] is None and f.health()["pending_bytes"] == 0
    f.close()
    f.close()  # twice: still no error
    assert p.read_text() == "earlier\none\n" + "".join(f"line {k}\n" for k in range(5)) + \
        "after\n"


def test_beyond_the_pending_limit_lines_are_dropped_and_counted(tmp_path, monkeypatch):
    monkeypatch.setattr(files, "MAX_PENDING_BYTES", 20)
    said = []
    f = AppendFile(tmp_path / "r.csv", said.append)

    def full(fd, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(files.os, "write", full)
    for _ in range(10):
        f.write("123456789\n")
    assert f.health()["dropped_lines"] == 8 and f.health()["pending_bytes"] == 20
    f.close()
    assert len(said) == 2 and "20 bytes unwritten" in said[1]


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_dev_full_never_raises():
    said = []
    f = AppendFile("/dev/full", said.append)
    for _ in range(100):
        f.write("x" * 100 + "\n")
    f.close()
    assert said and f.health()["write_errors"] >= 100
