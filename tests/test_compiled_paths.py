"""The compiled hot paths give the numbers of their Python versions to the last bit.

* ``step_kernel``: the numeric body of a filter step (prefilter, vibration noise,
  prediction, rows, gate, exclusions, update, outputs, flow angles) against
  ``Pipeline._filter``, through whole logs with the monitors on (GNSS, RPM and pitot
  faults: exclusions and gated fixes);
* ``detector_kernel``: ``InnovationDetector.update`` against the object version on
  random innovations with gaps, resets, NaN and rate changes.
"""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest
from conftest import SITL_PLANE, SITL_QUADPLANE

from synthair_companion.core import step_kernel
from synthair_companion.monitors import detector_kernel, sensors
from synthair_companion.monitors.config import Criterion
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from synthair_companion.sim import SimConfig, simulate_to_files

pytestmark = pytest.mark.skipif(step_kernel.step_kernel is None, reason="needs numba")


def _rep(x):
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return tuple((f.name, _rep(getattr(x, f.name))) for f in dataclasses.fields(x))
    if isinstance(x, dict):
        return tuple(sorted((k, _rep(v)) for k, v in x.items()))
    if isinstance(x, list | tuple):
        return tuple(_rep(v) for v in x)
    if isinstance(x, float):
        return "nan" if math.isnan(x) else x.hex()
    return x


def _run(log, profile: str, estimator: str | None, compiled: bool, **kw):
    prof = load_profile(profile)
    mp = MonitoredPipeline(prof, estimator)
    if not compiled:
        mp.pipeline._can_compile = lambda: False
    run = process_tlog(log, prof, pipeline=mp, parallel=False, **kw)
    assert mp.pipeline._can_compile() is compiled
    p = mp.pipeline
    return (_rep(run.results), _rep(mp.events), _rep(p.counters),
            _rep((p.ekf.x.tolist(), p.ekf.P.tolist(), p.ekf.accel_var_floor)))


@pytest.fixture(scope="module")
def faulty_vsqp(tmp_path_factory):
    log = tmp_path_factory.mktemp("compiled") / "vsqp.tlog"
    simulate_to_files(SimConfig("vsqp-transition", seed=5, duration_s=140.0,
                                faults=["gnss-zero@45/8", "rpm-zero@75/6",
                                        "pitot-drop@100/8"]), log)
    return log


@pytest.mark.parametrize("log,profile,estimator,end_s", [
    (SITL_PLANE, "kinematic", None, 200.0),
    (SITL_QUADPLANE, "quadplane", "force-model", 200.0),
    (SITL_QUADPLANE, "quadplane", "kinematic", 120.0),
])
def test_compiled_step_equals_the_python_step_on_shared_logs(log, profile, estimator, end_s):
    fast = _run(log, profile, estimator, True, end_s=end_s)
    slow = _run(log, profile, estimator, False, end_s=end_s)
    assert len(fast[0]) > 1000
    assert fast == slow


def test_compiled_step_equals_the_python_step_through_faults(faulty_vsqp):
    fast = _run(faulty_vsqp, "vsqp", None, True)
    slow = _run(faulty_vsqp, "vsqp", None, False)
    assert len(fast[1]) >= 2  # events: exclusions happened
    assert fast == slow


def test_exclusion_bits_follow_the_measurement_names():
    from synthair_companion.core.pipeline import MEAS_NAMES, _exclusion_bits

    assert _exclusion_bits({"gnss"}) == 0b111
    assert _exclusion_bits({"accel_z", "sideslip"}) == (1 << MEAS_NAMES.index("accel_z")
                                                        | 1 << MEAS_NAMES.index("sideslip"))


# ------------------------------------------------------------------ detector kernel
def _detector(compiled: bool, *args) -> sensors.InnovationDetector:
    kernel = detector_kernel.update_kernel
    try:
        if not compiled:
            detector_kernel.update_kernel = None
        return sensors.InnovationDetector(*args)
    finally:
        detector_kernel.update_kernel = kernel


def _same(a: float, b: float) -> bool:
    return a == b or (a != a and b != b)


@pytest.mark.parametrize("seed", range(12))
def test_compiled_detector_equals_the_object_detector(seed):
    rng = random.Random(seed)
    high = Criterion(threshold=rng.uniform(0.2, 3.0), time_s=rng.choice([0.0, 0.12, 2.0]),
                     enabled=rng.random() > 0.2)
    der = Criterion(threshold=rng.uniform(0.5, 30.0), time_s=rng.choice([0.0, 0.12, 0.5]),
                    enabled=rng.random() > 0.2)
    args = (rng.choice([0.1, 1.0, 5.0]), high, der, rng.choice([1.0, 5.0]),
            rng.choice([3.0, 6.0]))
    fast, slow = _detector(True, *args), _detector(False, *args)
    assert fast._state is not None and slow._state is None
    t = 1000.0
    for _ in range(3000):
        # mostly regular steps; sometimes a repeat, a step back or a gap (a reset)
        t += (rng.choice([0.04, 0.1, 0.2]) if rng.random() < 0.97
              else rng.choice([0.0, -0.5, 1.5, 3.0]))
        x = rng.gauss(0.0, 1.0) * (10.0 if rng.random() < 0.02 else 1.0)
        if rng.random() < 0.002:
            x = math.nan
        floors = (rng.uniform(0, 2), rng.uniform(0, 5)) if rng.random() < 0.5 else ()
        assert fast.update(t, x, *floors) == slow.update(t, x, *floors)
        assert _same(fast.value, slow.value)
        for name in ("value", "derivative", "noise_known", "derivative_rms", "value_rms"):
            assert _same(getattr(fast.sig, name), getattr(slow.sig, name)), name
        if rng.random() < 0.003:
            fast.reset()
            slow.reset()


def test_detector_state_layout_is_complete():
    assert sorted(detector_kernel.STATE.values()) == list(range(detector_kernel.N_STATE))
    assert sorted(detector_kernel.CONFIG.values()) == list(range(detector_kernel.N_CONFIG))
    assert np.zeros(detector_kernel.N_STATE).shape == (len(detector_kernel.STATE),)


def test_norm_threshold_shortcut_answers_as_numpy():
    """The GNSS consistency check compares numpy's norm with a limit; the shortcut
    decides from the plain sum of squares away from the threshold, numpy near it."""
    from synthair_companion.monitors.runner import _norm3, _norm3_below

    rng = np.random.default_rng(4)
    cases = [tuple(v) + (lim,) for v, lim in zip(rng.normal(0, 2, (20000, 3)),
                                                  rng.uniform(1.0, 6.0, 20000), strict=True)]
    for a, b, c in rng.normal(0, 2, (2000, 3)).tolist():  # on the threshold itself
        cases.append((a, b, c, _norm3(a, b, c)))
        cases.append((a, b, c, math.nextafter(_norm3(a, b, c), math.inf)))
    cases += [(math.nan, 0.0, 0.0, 1.0), (math.inf, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, math.inf),
              (1e-300, 0.0, 0.0, 1.0), (3.0, 4.0, 0.0, 5.0), (0.0, 0.0, 0.0, math.nan)]
    for a, b, c, lim in cases:
        assert _norm3_below(a, b, c, lim) == (_norm3(a, b, c) < lim), (a, b, c, lim)


@pytest.mark.parametrize("seed", range(6))
def test_compiled_glr_equals_the_numpy_glr(seed):
    """The ramp GLR's compiled evaluation adds in numpy's cumsum order: same numbers,
    first maximum included (ties, windows too young for any onset, constant data)."""
    from synthair_companion.core.ekf_kernels import HAVE_NUMBA
    from synthair_companion.monitors.glr import glr_evaluate, glr_evaluate_py

    if not HAVE_NUMBA:
        pytest.skip("numba cannot run here: only the numpy path exists")
    rng = np.random.default_rng(seed)
    for _ in range(400):
        n = int(rng.integers(0, 200))
        w = rng.choice([0.05, 0.1, 0.126], n) * rng.uniform(0.9, 1.1, n)
        w[:1] = 0.0
        t = 1000.0 + np.cumsum(w)
        kind = rng.integers(0, 3)
        d = (rng.normal(0, 1, n) if kind == 0 else np.zeros(n) if kind == 1
             else -2.5 * np.maximum(t - t[n // 2], 0) if n else np.zeros(0))
        sigma = float(rng.uniform(0.3, 3.0))
        md = float(rng.choice([0.0, 1.2, 50.0]))
        assert glr_evaluate(t, d, w, md, sigma) == glr_evaluate_py(t, d, w, md, sigma)


def test_glr_window_buffer_matches_a_plain_window():
    """RampGlr keeps its window in growing, compacted arrays; it must hold exactly the
    samples of the last window_s seconds, as a plain list would."""
    from synthair_companion.monitors.glr import RampGlr, glr_evaluate_py

    rng = np.random.default_rng(7)
    g = RampGlr(6.0)
    ts, ds, ws = [], [], []
    t = 0.0
    for k in range(5000):
        t += float(rng.choice([0.02, 0.05, 0.1])) if k % 997 else 1.5  # a gap resets
        r = float(rng.normal())
        base = g.baseline
        g.update(t, r, 1.0, freeze_baseline=True)
        if k % 997 == 0 or base is None:
            ts, ds, ws = [], [], []
            base = r
        ws.append(t - ts[-1] if ts else 0.0)
        ts.append(t)
        ds.append(r - base)
        while ts[0] < t - 6.0:
            del ts[0], ds[0], ws[0]
        i0, i1 = g._i0, g._i1
        assert g._buf[0, i0:i1].tolist() == ts and g._buf[1, i0:i1].tolist() == ds
        assert g._buf[2, i0:i1].tolist() == ws
        if k % 10 == 0:
            st = g._evaluate(1.0)
            assert (st.statistic, st.slope_mps2, st.error_mps, st.onset_s) == glr_evaluate_py(
                np.array(ts), np.array(ds), np.array(ws), g.min_duration_s, 1.0)


@pytest.mark.parametrize("nd", [0, 1, 2, 3, 4, 6])
def test_compiled_fixed_point_text_is_pythons(nd):
    """outputs/fixed_format.py writes '%.{nd}f' % x byte for byte: random values over
    many magnitudes, exact binary ties (half to even), values next to a decimal tie,
    signed zeros and tiny negatives, epoch times; NaN and inf are empty fields; the
    Python reference of the kernel agrees."""
    from synthair_companion.outputs.fixed_format import (
        SCALED_LIMIT,
        _put_fixed,
        format_block,
        python_fixed,
    )

    if format_block is None:
        pytest.skip("numba not installed")
    rng = np.random.default_rng(nd)
    xs = np.concatenate([
        rng.normal(0.0, 30.0, 20000),
        rng.uniform(-1, 1, 20000) * 10.0 ** rng.uniform(-9, 7, 20000),
        1.7e9 + rng.uniform(0, 3600, 5000),
        [k / 10**nd + 0.5 / 10**nd for k in range(-500, 500)],
        [0.5, 1.5, 2.5, 0.125, -0.125, 0.375, 2.675, 1.0005, -2.5],
        [0.0, -0.0, -1e-12, 1e-300, -1e-300, np.nan, np.inf, -np.inf],
    ])
    xs = xs[np.where(np.isfinite(xs), np.abs(xs), 0.0) * 10.0**nd < SCALED_LIMIT]
    book = np.frombuffer(b"x", np.uint8)
    out = format_block(xs.reshape(-1, 1), np.array([nd]), np.zeros(len(xs), np.int64),
                       book, np.array([0, 1]))
    got = out.tobytes().decode().split("\n")[:-1]
    assert got == [python_fixed(float(x), nd) + ",x" for x in xs]
    buf = np.empty(64, np.uint8)
    for x in xs[::97]:
        k = _put_fixed(float(x), nd, buf, 0)
        assert buf[:k].tobytes().decode() == python_fixed(float(x), nd)
    # beyond the exact range the block is refused (the writer formats it in Python)
    big = np.array([[SCALED_LIMIT / 10.0**nd]])
    assert format_block(big, np.array([nd]), np.zeros(1, np.int64), book,
                        np.array([0, 1])).size == 0
