"""Each kernel compiled gives the numbers of the same source run uncompiled.

* ``ekf_step.step``: a filter step (prefilter, vibration noise, prediction, rows,
  gate, exclusions, update, outputs, flow angles), compiled and plain, in each shape
  of the filter (kinematic; force model with gust states, bias states, both), with
  the monitors on (GNSS, RPM and pitot faults: exclusions and gated fixes);
* ``detector_kernel``: ``InnovationDetector.update`` against the object version on
  random innovations with gaps, resets, NaN and rate changes;
* ``pitot_sample``: ``PitotMonitor.sample`` compiled against its plain run, every
  unit's state and the events after every call, on logs with injected pitot faults
  and configurations that make every criterion fire.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from bitimage import rep as _rep
from conftest import ALFA, DATA, SITL_PLANE, SITL_QUADPLANE

from synthair_companion.cli import main
from synthair_companion.compiled import HAVE_COMPILED
from synthair_companion.core import ekf, ekf_step
from synthair_companion.monitors import detector_kernel, sensors
from synthair_companion.monitors.config import Criterion
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import Profile, load_profile

pytestmark = pytest.mark.skipif(not HAVE_COMPILED, reason="numba cannot run here: only the "
                                "plain kernels exist, nothing to compare them with")


def _vsqp(gust_sigma_mps: float | None, q_model_bias: list[float] | None):
    """The VSQP profile with the given gust and model-bias states."""
    d = load_profile("vsqp").model_dump()
    d["noise"]["gust_sigma_mps"] = gust_sigma_mps
    d["noise"]["q_model_bias"] = q_model_bias
    return Profile.model_validate(d)


def _run(log, prof, estimator: str | None, compiled: bool, **kw):
    mp = MonitoredPipeline(prof, estimator)
    with pytest.MonkeyPatch.context() as m:
        if not compiled:
            m.setattr(ekf, "step_kernel", ekf_step.step)
        assert (ekf.step_kernel is ekf_step.step) is not compiled
        run = process_tlog(log, prof, pipeline=mp, parallel=False, **kw)
    p = mp.pipeline
    return (_rep(run.results), _rep(mp.events), _rep(p.counters),
            _rep((p.ekf.x.tolist(), p.ekf.P.tolist(), p.ekf.fs.tolist())), p.ekf.n)


#: each shape of the filter the one step source has: (log, profile, estimator, end_s,
#: states); the VSQP flight has a GNSS, an RPM and a pitot fault (exclusions, the GNSS
#: re-admission that restarts the velocity, gated fixes)
SHAPES = {
    "kinematic": (SITL_PLANE, lambda: load_profile("kinematic"), None, 100.0, 6),
    "force model, gusts": ("faulty_vsqp", lambda: load_profile("vsqp"), None, None, 8),
    "force model, model bias": ("faulty_vsqp", lambda: _vsqp(None, [1e-6, 0.0, 1e-6]),
                                None, None, 8),
    "force model, gusts and bias": ("faulty_vsqp", lambda: _vsqp(2.2, [1e-6, 0.0, 0.0]),
                                    None, None, 9),
}


@pytest.mark.parametrize("shape", list(SHAPES))
def test_compiled_step_equals_the_plain_step(shape, request):
    """ekf_step.step compiled and run as plain Python, with the monitors on: the same
    results, events, counters and final state to the last bit."""
    log, profile, estimator, end_s, n = SHAPES[shape]
    if log == "faulty_vsqp":
        log = request.getfixturevalue("faulty_vsqp")
    prof = profile()
    fast = _run(log, prof, estimator, True, end_s=end_s)
    slow = _run(log, prof, estimator, False, end_s=end_s)
    assert len(fast[0]) > 1000 and fast[4] == n
    if log != SITL_PLANE:
        assert len(fast[1]) >= 2  # events: exclusions happened
    assert fast == slow


def test_exclusion_bits_follow_the_measurement_names():
    from synthair_companion.core.pipeline import MEAS_NAMES, exclusion_bits

    assert exclusion_bits({"gnss"}) == 0b111
    assert exclusion_bits({"accel_z", "sideslip"}) == (1 << MEAS_NAMES.index("accel_z")
                                                        | 1 << MEAS_NAMES.index("sideslip"))


# ------------------------------------------------------------------ detector kernel
def _detector(compiled: bool, *args) -> sensors.InnovationDetector:
    d = sensors.InnovationDetector(*args)
    d.plain = not compiled
    return d


def _same(a: float, b: float) -> bool:
    return a == b or (a != a and b != b)


@pytest.mark.parametrize("seed", range(12))
def test_compiled_detector_equals_the_plain_one(seed):
    """detector_kernel.py compiled and as plain Python: the same answers and state to
    the last bit (NaN equal to NaN), through repeats, steps back, gaps and resets."""
    from synthair_companion.compiled import HAVE_COMPILED

    if not HAVE_COMPILED:
        pytest.skip("numba cannot run here: only the plain run exists")
    rng = random.Random(seed)
    high = Criterion(threshold=rng.uniform(0.2, 3.0), time_s=rng.choice([0.0, 0.12, 2.0]),
                     enabled=rng.random() > 0.2)
    der = Criterion(threshold=rng.uniform(0.5, 30.0), time_s=rng.choice([0.0, 0.12, 0.5]),
                    enabled=rng.random() > 0.2)
    args = (rng.choice([0.1, 1.0, 5.0]), high, der, rng.choice([1.0, 5.0]),
            rng.choice([3.0, 6.0]))
    fast, slow = _detector(True, *args), _detector(False, *args)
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
        assert repr(fast._state.tolist()) == repr(slow._state.tolist())
        if rng.random() < 0.003:
            fast.reset()
            slow.reset()


def test_detector_state_layout_is_complete():
    from synthair_companion.monitors import criteria as C

    # the detector kernel hands criteria.signal_update a block in its SIG_ layout
    for name in ("VALUE", "DERIVATIVE", "PREV", "HAVE_PREV", "PREV_T", "HAVE_PREV_T", "MS",
                 "VS", "N", "LEARNT_S"):
        assert getattr(detector_kernel, f"S_{name}") == getattr(C, f"SIG_{name}"), name
    assert detector_kernel.LP_BLOCK == C.SIG_LP
    assert sorted(detector_kernel.STATE.values()) == list(range(detector_kernel.N_STATE))
    assert sorted(detector_kernel.CONFIG.values()) == list(range(detector_kernel.N_CONFIG))
    assert np.zeros(detector_kernel.N_STATE).shape == (len(detector_kernel.STATE),)


def test_norm_threshold_shortcut_answers_as_numpy():
    """The GNSS consistency check compares numpy's norm with a limit; the shortcut
    decides from the plain sum of squares away from the threshold, numpy near it."""
    from synthair_companion.monitors.gnss_isolation import norm3, norm3_below

    rng = np.random.default_rng(4)
    cases = [tuple(v) + (lim,) for v, lim in zip(rng.normal(0, 2, (20000, 3)),
                                                  rng.uniform(1.0, 6.0, 20000), strict=True)]
    for a, b, c in rng.normal(0, 2, (2000, 3)).tolist():  # on the threshold itself
        cases.append((a, b, c, norm3(a, b, c)))
        cases.append((a, b, c, math.nextafter(norm3(a, b, c), math.inf)))
    cases += [(math.nan, 0.0, 0.0, 1.0), (math.inf, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, math.inf),
              (1e-300, 0.0, 0.0, 1.0), (3.0, 4.0, 0.0, 5.0), (0.0, 0.0, 0.0, math.nan)]
    for a, b, c, lim in cases:
        assert norm3_below(a, b, c, lim) == (norm3(a, b, c) < lim), (a, b, c, lim)


def _glr_by_definition(t_abs, d, w, min_duration_s, sigma):
    """glr.py's definition, onset by onset: s_hat(t0) = sum(d tau dt) / sum(tau^2 dt),
    L(t0) = sum(d tau dt)^2 / (sigma^2 sum(tau^2 dt)), tau = t - t0 over t >= t0; the
    first maximum over the onsets (L = 0 where an onset is not a candidate) and its
    index, zeros where none is."""
    rows = []
    for j in range(len(t_abs)):
        tau = t_abs[j:] - t_abs[j]
        num = float(np.sum(d[j:] * tau * w[j:]))
        den = float(np.sum(tau * tau * w[j:]))
        ok = den > 1e-9 and t_abs[-1] - t_abs[j] >= min_duration_s
        rows.append((num * num / den / sigma**2 if ok else 0.0, num / den if ok else 0.0,
                     t_abs[j] - t_abs[-1], ok, j))
    if not any(r[3] for r in rows):
        return (0.0, 0.0, 0.0, 0.0, 0)
    lam, slope, onset, _, j = max(rows, key=lambda r: r[0])  # the first of equal maxima
    return (lam, slope, -slope * onset, onset, j)


@pytest.mark.parametrize("seed", range(6))
def test_glr_evaluate_is_its_definition(seed):
    """The ramp GLR's one implementation (suffix sums in one loop, compiled into the
    pitot kernel) against the formula of glr.py evaluated onset by onset; ties, windows
    too young for any onset and constant data included."""
    from synthair_companion.compiled import njit
    from synthair_companion.monitors.glr import glr_evaluate

    rng = np.random.default_rng(seed)
    compiled = njit(glr_evaluate) if njit is not None else None  # the JIT's, alone
    for _ in range(200):
        n = int(rng.integers(0, 120))
        w = rng.choice([0.05, 0.1, 0.126], n) * rng.uniform(0.9, 1.1, n)
        w[:1] = 0.0
        t = 1000.0 + np.cumsum(w)
        kind = rng.integers(0, 3)
        d = (rng.normal(0, 1, n) if kind == 0 else np.zeros(n) if kind == 1
             else -2.5 * np.maximum(t - t[n // 2], 0) if n else np.zeros(0))
        sigma = float(rng.uniform(0.3, 3.0))
        md = float(rng.choice([0.0, 1.2, 50.0]))
        got = glr_evaluate(t, d, w, md, sigma)
        want = _glr_by_definition(t, d, w, md, sigma) if n >= 3 else (0.0, 0.0, 0.0, 0.0, 0)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
        if compiled is not None:
            assert compiled(t, d, w, md, sigma) == got


# ------------------------------------------------------------------ pitot kernel
def _pitot_monitor(cfg, compiled: bool):
    from synthair_companion.monitors.pitot import PitotMonitor

    pm = PitotMonitor(cfg)
    pm.plain = not compiled
    return pm


def _bits(x) -> bytes:
    """A float64 array's bytes with every NaN made one NaN: equal exactly where the
    repr of every element is (-0.0 is not 0.0, NaN is NaN), without a repr per float."""
    x = np.asarray(x, np.float64)
    return np.where(np.isnan(x), np.nan, x).tobytes()


def _pitot_state(pm) -> tuple:
    """The units' arrays, bit by bit: every state and the GLR window's live columns
    (its bytes as they are)."""
    from synthair_companion.monitors.glr import window

    return (_bits(np.concatenate(pm._states)),
            np.ascontiguousarray(window(pm._glr, pm._buf)).tobytes())


def _python_side(pm) -> tuple:
    return (pm.faulty, pm.suspect, pm.suspect_since, pm.criterion, pm.detected_at,
            pm.detections, pm.residual_mps, pm.suspended_reason, pm._rx, pm._last_sample_t,
            pm.res.value, pm.res.derivative, pm.cusum.baseline, pm.lift.gap_mps,
            pm.lift.gap_rms_mps, pm.lift.v_lift_mps, pm.glr.baseline, pm.glr.last)


def _pitot_calls(log, profile: str, end_s: float | None = None):
    """Every call a MonitoredPipeline makes to its pitot monitor on ``log``: the
    monitor's inputs (its events feed nothing back into them)."""
    prof = load_profile(profile)
    mp = MonitoredPipeline(prof)
    pm, calls = mp.pitot, []
    sample, timeout = pm.sample, pm.check_timeout

    def record_sample(*a):
        calls.append(("sample", a))
        return sample(*a)

    def record_timeout(*a):
        calls.append(("check_timeout", a))
        return timeout(*a)

    pm.sample, pm.check_timeout = record_sample, record_timeout
    process_tlog(log, prof, pipeline=mp, parallel=False, keep_results=False, end_s=end_s)
    return mp.cfg.pitot, calls


def _with_gap(calls, t0: float, t1: float):
    """The calls without the pitot samples in [t0, t1) s of the first one: a silent
    pitot (``missing``), then intervals over 1 s that restart every filter."""
    start = next(a[0] for kind, a in calls if kind == "sample")
    return [(k, a) for k, a in calls
            if not (k == "sample" and t0 <= a[0] - start < t1)]


def _pitot_variants(cfg):
    """The configuration and variants that make every criterion fire on these logs."""
    from synthair_companion.monitors.config import PitotSection

    d = cfg.model_dump()
    off = {"enabled": False}
    yield "default", cfg
    yield "no lift", PitotSection(**{**d, "lift": {**d["lift"], **off}})
    yield "ramp tests only", PitotSection(**{**d, "lift": {**d["lift"], **off},
                                             "high": {**d["high"], **off},
                                             "derivative": {**d["derivative"], **off}})
    yield "two-sided", PitotSection(**{
        **d, "lift": {**d["lift"], **off},
        "glr": {**d["glr"], "direction": "both", "threshold": 6.0, "window_s": 30.0},
        "cusum": {**d["cusum"], "direction": "both", "threshold": 5.0}})
    # the drift to the CUSUM alone (the residual's long-run sigma made it slower than
    # ``low`` on these logs)
    yield "cusum only", PitotSection(**{**d, **{k: {**d[k], **off} for k in (
        "lift", "high", "derivative", "glr", "low")}})
    yield "low only", PitotSection(**{**d, **{k: {**d[k], **off} for k in (
        "lift", "high", "derivative", "glr", "cusum")}})
    yield "strict", PitotSection(**{**d, "max_sigma_mps": 0.3, "max_flow_angle_deg": 8.0})


@pytest.fixture(scope="module")
def pitot_logs(tmp_path_factory):
    """Pitot faults of every kind on the real flight (the lift reference works there)
    and on the SITL quadplane (hover rotors: not wing-borne, too slow)."""
    from synthair_companion.faults import parse_fault, rewrite_tlog

    tmp = tmp_path_factory.mktemp("pitot")
    faults = {
        "abrupt": (ALFA, ["pitot-drop@30/5", "pitot-ramp@55:-2.5/10", "pitot-frozen@85/6",
                          "pitot-const@105:8/4"]),
        "drift": (ALFA, ["pitot-ramp@30:-0.1"]),
        "quadplane": (SITL_QUADPLANE, ["pitot-drop@150/8", "pitot-ramp@300:-1.0/20"]),
    }
    out = {}
    for name, (src, specs) in faults.items():
        log = tmp / f"{name}.tlog"
        rewrite_tlog(src, log, [parse_fault(s) for s in specs], seed=3)
        quad = src == SITL_QUADPLANE
        cfg, calls = _pitot_calls(log, "quadplane" if quad else "kinematic",
                                  end_s=360.0 if quad else None)
        out[name] = cfg, calls
    cfg, calls = out["abrupt"]
    out["abrupt, silent 20-23 s"] = cfg, _with_gap(calls, 20.0, 23.0)
    return out


def test_compiled_pitot_monitor_equals_the_plain_one(pitot_logs):
    """pitot_sample.sample compiled and as plain Python, sample by sample: the same events
    and the same state to the last bit, for every criterion, every suspension and
    recovery; a compiled monitor pickled mid-flight carries on the same."""
    import pickle

    from synthair_companion.compiled import HAVE_COMPILED

    if not HAVE_COMPILED:
        pytest.skip("numba cannot run here: only the plain run exists")
    fired, reasons = set(), set()
    for name, (cfg0, calls) in pitot_logs.items():
        for variant, cfg in _pitot_variants(cfg0):
            fast, slow = _pitot_monitor(cfg, True), _pitot_monitor(cfg, False)
            for k, (kind, args) in enumerate(calls):
                ev_fast = getattr(fast, kind)(*args)
                ev_slow = getattr(slow, kind)(*args)
                where = (name, variant, k, kind, args[0])
                assert _rep(ev_fast) == _rep(ev_slow), where
                # the kernel's arrays to the bit after every call; the Python-side
                # fields to the bit (repr: a float's is its shortest round trip, so
                # -0.0 and NaN count) on every 7th sample and at events, == on the others
                assert _pitot_state(fast) == _pitot_state(slow), where
                bits = k % 7 == 0 or ev_fast
                a, b = _python_side(fast), _python_side(slow)
                assert (a == b and not bits) or repr(a) == repr(b), where
                fired.update(e.criterion for e in ev_fast)
                reasons.add((slow.suspended_reason or "")[:12])
                if k == len(calls) // 2:
                    fast = pickle.loads(pickle.dumps(fast))
    assert fired >= {"dead", "derivative", "high", "lift", "glr", "low", "cusum", "stuck",
                     "missing", "recovered"}, fired
    assert len(reasons) == 7, reasons  # none, and each of the six suspensions


def test_compiled_pitot_monitor_in_the_pipeline(pitot_logs, tmp_path):
    """The monitored pipeline with the compiled pitot monitor and with the plain one:
    the same results and events on a log with pitot faults."""
    from synthair_companion.compiled import HAVE_COMPILED
    from synthair_companion.faults import parse_fault, rewrite_tlog

    if not HAVE_COMPILED:
        pytest.skip("numba cannot run here: only the plain run exists")
    log = tmp_path / "f.tlog"
    rewrite_tlog(ALFA, log, [parse_fault("pitot-drop@40/6"), parse_fault("pitot-ramp@80:-2.5")],
                 seed=1)
    prof = load_profile("kinematic")
    runs = []
    for compiled in (True, False):
        mp = MonitoredPipeline(prof)
        mp.pitot = _pitot_monitor(mp.cfg.pitot, compiled)
        run = process_tlog(log, prof, pipeline=mp, parallel=False)
        runs.append((_rep(run.results), _rep(mp.events)))
    assert len(runs[0][1]) >= 3
    assert runs[0] == runs[1]


@pytest.mark.parametrize("unit", ["monitor", "residual", "limits", "glr", "cusum", "lift",
                                  "drift", "recovery"])
def test_pitot_unit_layouts_are_complete(unit):
    """Each unit's named slots and blocks cover its state array once, its configuration
    names cover its configuration array, and pitot_arrays builds both at those sizes."""
    import importlib

    from synthair_companion.monitors import criteria as C
    from synthair_companion.monitors import pitot_sample as PS
    from synthair_companion.monitors.config import PitotSection

    m = PS if unit == "monitor" else importlib.import_module(
        f"synthair_companion.monitors.{unit}")
    k = PS.UNITS.index(unit)
    states, configs = PS.pitot_arrays(PitotSection())
    assert states[k].shape == (m.N_STATE,) and configs[k].shape == (m.N_CONFIG,)
    if unit == "drift":  # drift.py's snapshot ring: S_RING onwards
        return
    blocks = getattr(m, "BLOCKS", {})
    slots = []
    for i in m.STATE.values():
        slots.extend(range(i, i + blocks[i]) if i in blocks else [i])
    assert sorted(slots) == list(range(m.N_STATE))
    assert sorted(m.CONFIG.values()) == list(range(m.N_CONFIG))
    # criteria.persist reads each time's HAVE_ flag in the slot after it
    assert (C.PS_HAVE_SINCE, C.PS_HAVE_LAST) == (C.PS_SINCE + 1, C.PS_LAST + 1)


def test_monitors_without_numba_give_the_same_events(tmp_path):
    """The monitored pipeline run as plain Python (numba's import blocked: the monitors'
    state then lives in lists) and compiled, on the real flight with pitot faults and on
    the VSQP excerpt with a GNSS and an RPM fault: the same events, the same fault
    columns, the same numbers to float tolerance."""
    import csv
    import json
    import subprocess
    import sys

    from synthair_companion.faults import parse_fault, rewrite_tlog

    cases = [(ALFA, "kinematic", ["pitot-drop@40/6", "pitot-ramp@80:-2.5"]),
             (DATA / "vsqp_transition_seed3_3440-3560s.tlog", "vsqp",
              ["gnss-zero@30/5", "rpm-zero@60/10"])]
    code = ("import sys; sys.modules['numba'] = None\n"
            "from synthair_companion.cli import main\n"
            "raise SystemExit(main(sys.argv[1:]))\n")
    for k, (src, profile, faults) in enumerate(cases):
        log = tmp_path / f"{k}.tlog"
        rewrite_tlog(src, log, [parse_fault(f) for f in faults], seed=1)
        runs = []
        for plain in (True, False):
            out, ev = tmp_path / f"{k}{plain}.csv", tmp_path / f"{k}{plain}.jsonl"
            args = ["process", str(log), "--profile", profile, "--out", str(out),
                    "--events", str(ev), "--quiet"]
            if plain:
                subprocess.run([sys.executable, "-c", code, *args], check=True, timeout=300)
            else:
                assert main(args) == 0
            rows = list(csv.DictReader(out.open()))
            events = [json.loads(line) for line in ev.open()]
            runs.append((rows, events))
        (rows_p, ev_p), (rows_c, ev_c) = runs
        assert len(ev_c) >= 3
        assert [(e["kind"], e["state"], e["criterion"], e["t_s"]) for e in ev_p] == [
            (e["kind"], e["state"], e["criterion"], e["t_s"]) for e in ev_c]
        assert len(rows_p) == len(rows_c)
        for a, b in zip(rows_p, rows_c, strict=True):
            for key in ("pitot_fault", "gnss_fault", "accel_fault", "rpm_fault", "valid"):
                assert a[key] == b[key]
            for key in ("airspeed_mps", "pitot_residual_mps"):
                if a[key] or b[key]:
                    assert float(a[key]) == pytest.approx(float(b[key]), rel=1e-9, abs=1e-9)


# ------------------------------------------------------------------ ahead of time
def test_the_jit_and_the_ahead_of_time_kernels_write_the_same_bytes(faulty_vsqp, tmp_path):
    """``synthair process`` with the kernels compiled ahead of time (the default where
    that module is built) and under numba's JIT (SYNTHAIR_KERNELS=jit), on a flight
    with faults (force model, gust states, the monitors' events): the same CSV and the
    same events to the byte. With the compiled-equals-plain tests above, the three ways
    of running the one source agree."""
    import os
    import subprocess
    import sys

    from synthair_companion import compiled

    if compiled.KERNELS != "aot":
        pytest.skip(f"the kernels here are {compiled.DESCRIPTION}: the ahead-of-time "
                    "module is not built (synthair kernels --build)")
    outs = {}
    for mode in ("auto", "jit"):
        env = {**os.environ, compiled.KERNELS_ENV: mode}
        chosen = subprocess.run(
            [sys.executable, "-c", "import synthair_companion.compiled as c; print(c.KERNELS)"],
            env=env, capture_output=True, text=True, check=True).stdout.strip()
        assert chosen == {"auto": "aot", "jit": "jit"}[mode]
        csv, events = tmp_path / f"{mode}.csv", tmp_path / f"{mode}.jsonl"
        subprocess.run([sys.executable, "-m", "synthair_companion", "process", str(faulty_vsqp),
                        "--profile", "vsqp", "--out", str(csv), "--events", str(events),
                        "--quiet"], env=env, check=True, timeout=300)
        outs[mode] = (csv.read_bytes(), events.read_bytes())
    assert outs["auto"][0].count(b"\n") > 1000 and outs["auto"][1].count(b"\n") >= 2
    assert outs["auto"] == outs["jit"]
