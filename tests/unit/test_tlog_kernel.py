"""The tlog record loop compiled (numba) and as plain Python agree exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from synthair_companion.compiled import HAVE_COMPILED
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.tlog import ScannedLog

LOG = Path(__file__).resolve().parents[1] / "data" / "alfa_carbonz_2018-07-18_engine_failure.tlog"


def _scan(buf: bytes, compiled: bool, **kw) -> tuple[list, tuple]:
    scanner = ScannedLog(buf, compiled=compiled, **kw)._scanner
    out = []
    while True:
        batch = scanner.next(5000)
        if not len(batch[0]):
            return out, tuple(scanner.totals().tolist())
        out.append(np.concatenate([batch[0].astype(np.int64)[:, None], batch[1][:, None],
                                   batch[2][:, None], batch[3][:, None], batch[4]], axis=1))


@pytest.mark.skipif(not HAVE_COMPILED, reason="numba cannot run here: nothing to compare")
@pytest.mark.parametrize("kw", [dict(wanted_ids=Decoder.WANTED, fast=True),
                                dict(wanted_ids=None, fast=False)])
def test_compiled_and_plain_record_loops_agree_on_a_stored_log(kw):
    buf = bytearray(LOG.read_bytes())
    rng = np.random.default_rng(7)
    for i in rng.integers(0, len(buf), 200):  # checksum failures, broken lengths
        buf[int(i)] = int(rng.integers(256))
    buf[len(buf) // 2 : len(buf) // 2] = b"\x00\xfe\x13garbage" * 4  # a resync
    compiled, totals_c = _scan(bytes(buf), True, **kw)
    plain, totals_p = _scan(bytes(buf), False, **kw)
    assert totals_c == totals_p and totals_c[1] > 50 and totals_c[2] > 0
    assert np.array_equal(np.concatenate(compiled), np.concatenate(plain))
