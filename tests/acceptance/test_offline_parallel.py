"""The two-process offline path gives exactly what the single-process path gives.

``process_tlog`` runs the log reading, decoding and the pipeline's front in a worker
process and the filter and monitors here (offline/parallel.py). Every output must be
the same to the last bit as feeding every sample through ``MonitoredPipeline.feed`` in
one process: step results (every field, inputs included), events and when they are
popped, counters, statistics, the decoder's and the front's final state. Also: the
fallbacks and that a failing or dying worker is reported, not waited for.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from bitimage import rep as _rep
from conftest import ALFA, SITL_PLANE, SITL_QUADPLANE, SITL_VTOL

from synthair_companion.core.pipeline import Pipeline
from synthair_companion.monitors.config import MonitorsSection
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import parallel as offline_parallel
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from synthair_companion.sim import SimConfig, simulate_to_files


def _run(log, profile: str, parallel: bool, monitors: MonitorsSection | None = None,
         **kw) -> dict:
    prof = load_profile(profile)
    mp = MonitoredPipeline(prof, None, monitors)
    popped = []
    run = process_tlog(log, prof, pipeline=mp, parallel=parallel,
                       on_result=lambda r: popped.append(_rep(mp.pop_events())), **kw)
    p = mp.pipeline
    return {
        "results": _rep(run.results), "reference_wind": _rep(run.reference_wind),
        "ground_velocity": _rep(run.ground_velocity),
        "log": _rep((run.log_start_rx_s, run.log_end_rx_s)), "tlog": _rep(run.tlog),
        "decoder": _rep((run.decoder.stats, run.decoder.time_offset_s,
                         run.decoder.pitot_ratio, run.decoder.system_id)),
        "counters": _rep((p.counters, p.sync.counters, p.sync.gap_restarts,
                          p.sync.last_velocity, p.takeoff.in_air)),
        "events": _rep(mp.events), "popped": popped, "state": _rep(mp.state),
        "ekf": _rep((p.ekf.x, p.ekf.P)),
        "tlog_counts": (run.tlog.records, run.tlog.bad_frames, run.tlog.resyncs),
    }


def _assert_same(log, profile, **kw) -> dict:
    one = _run(log, profile, False, **kw)
    two = _run(log, profile, True, **kw)
    for key in one:
        assert one[key] == two[key], key
    return one


@pytest.fixture(scope="module")
def frozen_gnss_vsqp(tmp_path_factory) -> Path:
    """A simulated VSQP flight with a frozen GNSS, an RPM and a pitot fault (events,
    exclusions); not conftest's ``faulty_vsqp`` (a zeroed GNSS, another seed)."""
    log = tmp_path_factory.mktemp("parallel") / "vsqp_faults.tlog"
    simulate_to_files(SimConfig("vsqp-transition", seed=3, duration_s=150.0,
                                faults=["gnss-frozen@50/10", "rpm-zero@80/5",
                                        "pitot-drop@110/10"]), log)
    return log


@pytest.mark.parametrize("log,profile", [
    (SITL_PLANE, "kinematic"),
    (SITL_QUADPLANE, "quadplane"),
    (ALFA, "kinematic"),
    (SITL_VTOL, "quadplane"),
])
def test_shared_logs_give_the_same_outputs_on_both_paths(log, profile):
    out = _assert_same(log, profile)
    assert len(out["results"]) > 300


def test_a_simulated_flight_with_faults_gives_the_same_outputs(frozen_gnss_vsqp):
    out = _assert_same(frozen_gnss_vsqp, "vsqp")
    assert len(out["events"]) >= 2 and len(out["results"]) > 3000


def test_the_vote_and_a_gnss_loss_give_the_same_outputs(tmp_path):
    """The monitors' own copy of the last fix (the vote's reference, the wind restored
    on isolation, the GNSS loss): the parallel path's synchroniser runs in the worker,
    and its main-side copy is never fed. Before, ``synthair process`` blamed the pitot
    for this RPM fault (``glr`` at 121.4 s) where one process named the RPM."""
    log = tmp_path / "vote.tlog"
    simulate_to_files(SimConfig("vsqp-transition", seed=3,
                                faults=["rpm-zero@120/10", "gnss-loss@160/3"]), log)
    _assert_same(log, "vsqp")
    prof = load_profile("vsqp")
    mp = MonitoredPipeline(prof)
    process_tlog(log, prof, pipeline=mp, parallel=True)
    got = {(e.kind, e.criterion) for e in mp.events if e.state == "detected"}
    assert got == {("rpm_fault", "model_vote"), ("gnss_fault", "lost")}, got


def test_windows_and_disabled_monitors_give_the_same_outputs(frozen_gnss_vsqp):
    _assert_same(frozen_gnss_vsqp, "vsqp", start_s=30.0, end_s=100.0)
    _assert_same(SITL_PLANE, "kinematic", end_s=60.0)
    _assert_same(frozen_gnss_vsqp, "vsqp", monitors=MonitorsSection(enabled=False))


def test_a_damaged_log_gives_the_same_outputs(tmp_path):
    """Bad CRCs, garbage (resyncs), non-finite fields and a cut-off end."""
    buf = bytearray(SITL_PLANE.read_bytes()[:2_500_000])
    rng = np.random.default_rng(7)
    for i in rng.integers(0, len(buf), 400):
        buf[int(i)] = int(rng.integers(256))
    buf[1_000_000:1_000_000] = b"\x00\xfe\x13garbage" * 50
    log = tmp_path / "damaged.tlog"
    log.write_bytes(bytes(buf))
    out = _assert_same(log, "kinematic")
    records, bad_frames, resyncs = out["tlog_counts"]
    assert records > 10_000 and bad_frames > 50 and resyncs > 0


def test_plain_pipeline_and_kept_results_are_the_same(tmp_path):
    prof = load_profile("quadplane")
    a = process_tlog(SITL_QUADPLANE, prof, "force-model", end_s=90.0, parallel=False)
    b = process_tlog(SITL_QUADPLANE, prof, "force-model", end_s=90.0, parallel=True)
    assert _rep(a.results) == _rep(b.results) and len(a.results) > 1000
    assert _rep(a.pipeline.counters) == _rep(b.pipeline.counters)
    assert _rep(a.tlog) == _rep(b.tlog)


def test_which_path_is_taken(monkeypatch, tmp_path):
    prof = load_profile("kinematic")
    assert offline_parallel.use_worker(SITL_PLANE, Pipeline(prof), None)  # large file: auto
    assert not offline_parallel.use_worker(SITL_PLANE, Pipeline(prof), False)
    assert not offline_parallel.use_worker(SITL_PLANE.read_bytes(), Pipeline(prof), True)
    small = tmp_path / "small.tlog"
    small.write_bytes(SITL_PLANE.read_bytes()[:200_000])
    assert not offline_parallel.use_worker(small, Pipeline(prof), None)
    assert offline_parallel.use_worker(small, Pipeline(prof), True)

    class Custom(Pipeline):
        pass

    assert not offline_parallel.use_worker(SITL_PLANE, Custom(prof), True)
    patched = Pipeline(prof)
    patched.feed = lambda s: None
    assert not offline_parallel.use_worker(SITL_PLANE, patched, True)
    monkeypatch.setattr(offline_parallel.sys, "platform", "darwin")
    assert not offline_parallel.use_worker(SITL_PLANE, Pipeline(prof), True)
    monkeypatch.setattr(offline_parallel.sys, "platform", "linux")
    monkeypatch.setattr(offline_parallel.multiprocessing, "get_all_start_methods",
                        lambda: ["spawn"])
    assert not offline_parallel.use_worker(SITL_PLANE, Pipeline(prof), True)


def test_a_failing_worker_is_reported(monkeypatch):
    def broken(*_a, **_k):
        raise ValueError("decoder exploded")
        yield

    monkeypatch.setattr(offline_parallel, "iter_sample_batches", broken)
    with pytest.raises(RuntimeError, match="decoder exploded"):
        process_tlog(ALFA, load_profile("kinematic"), parallel=True)


def test_a_dying_worker_is_reported(monkeypatch):
    def dies(*_a, **_k):
        os._exit(3)
        yield

    monkeypatch.setattr(offline_parallel, "iter_sample_batches", dies)
    with pytest.raises(RuntimeError, match="exited without a result"):
        process_tlog(ALFA, load_profile("kinematic"), parallel=True)


def test_an_error_in_the_callback_stops_the_worker():
    def on_result(_res):
        raise KeyError("stop here")

    with pytest.raises(KeyError, match="stop here"):
        process_tlog(SITL_PLANE, load_profile("kinematic"), on_result=on_result,
                     parallel=True)


@pytest.mark.parametrize("parallel", [False, True])
def test_on_reference_sees_what_kept_results_store(parallel):
    """``on_reference`` (what ``synthair process`` scores from, without keeping the
    results) gets, step by step, the result, the autopilot's wind and the ground
    velocity that ``keep_results`` stores, on both paths."""
    prof = load_profile("kinematic")
    kept = process_tlog(ALFA, prof, parallel=parallel)
    seen = []
    streamed = process_tlog(ALFA, prof, parallel=parallel, keep_results=False,
                            on_reference=lambda r, w, g: seen.append((r, w, g)))
    assert not streamed.results and len(seen) == len(kept.results) > 1000
    assert _rep([r for r, _, _ in seen]) == _rep(kept.results)
    assert [w for _, w, _ in seen] == kept.reference_wind
    assert [g for _, _, g in seen] == kept.ground_velocity
    assert any(w is not None for _, w, _ in seen)
