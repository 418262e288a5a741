"""The GLR unit's window (monitors/glr.py): as lists (where numba cannot run) and as a
numpy array, through compaction and growth, the same statistics and state."""

from __future__ import annotations

import numpy as np

from synthair_companion.monitors import glr as G
from synthair_companion.monitors.config import GlrSection


def test_list_and_array_windows_agree_through_compaction_and_growth():
    rng = np.random.default_rng(3)
    c = G.glr_config(GlrSection(window_s=40.0))  # 400 samples live: the array must grow
    runs = []
    for plain in (True, False):
        s, buf = G.glr_state(), G.glr_window_array(plain)
        t, out = 0.0, []
        for k in range(3000):
            t += float(rng.uniform(0.08, 0.12)) if k != 1500 else 2.0  # a gap: reset
            r = float(rng.normal(0.0, 1.0)) - (0.01 * k if k > 2000 else 0.0)
            if G.glr_full(s, buf):
                buf = G.make_room(s, buf)
            G.glr_update(s, c, buf, t, r, 20.0, 1.5, False)
            out.append((s.tolist(), G.window(s, buf).tobytes()))
        runs.append((out, len(buf[0])))
        rng = np.random.default_rng(3)
    assert runs[0][1] == runs[1][1] > G.WINDOW_COLUMNS
    assert runs[0][0] == runs[1][0]
