"""Offline processing of a tlog through the one pipeline (what ``synthair process``,
``evaluate``, the benchmarks and the tests share).

A long log is processed on two cores: a worker process reads and decodes the log and
runs the pipeline's front (plausibility check, synchroniser, takeoff detector: a
function of the sample stream alone, see ``SampleFront``) while this process runs the
filter and the monitors on what it sends. The worker sends, in sample order, exactly
what the filter side of ``feed`` sees (step inputs, velocity and pitot samples,
rejections), so the results are those of feeding every sample here (the tests hold
the two paths equal). Short logs, ``bytes`` input, pipelines of other types and
systems other than Linux take the single-process path.

``decoding`` reads a log into samples, ``serial`` is the single-process path (and
the :class:`OfflineRun` both fill), ``parallel`` the two-process one.
"""

from __future__ import annotations

import gc
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from synthair_companion.core import samples as S
from synthair_companion.core.pipeline import Pipeline, StepResult
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline.decoding import iter_sample_batches, iter_samples
from synthair_companion.offline.parallel import process_parallel, use_worker
from synthair_companion.offline.serial import OfflineRun, ResultSink, process_serial
from synthair_companion.settings.profile import Profile

__all__ = ["OfflineRun", "iter_sample_batches", "iter_samples", "process_tlog"]


def process_tlog(
    path: str | Path | bytes,
    profile: Profile,
    estimator: str | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    on_result: Callable[[StepResult], None] | None = None,
    keep_results: bool = True,
    pipeline: Pipeline | MonitoredPipeline | None = None,
    parallel: bool | None = None,
    on_reference: Callable[[StepResult, S.Vec3 | None, S.Vec3 | None], None] | None = None,
) -> OfflineRun:
    """Run the pipeline over a tlog as fast as possible. ``on_result`` sees each step
    as it is produced (monitors, CSV writers, progress) so a long log need not be kept
    in memory (``keep_results=False``). ``on_reference``, if given, sees each step
    after ``on_result`` with what ``keep_results`` would store beside it: the
    autopilot's latest WIND (NED, None before the first) and the ground velocity of
    the step's fix (None without one).

    ``parallel``: None decides by the log's size; False keeps one process; True uses
    the worker process wherever it can (``bytes`` input and pipelines of other types
    than Pipeline and MonitoredPipeline always take the single-process path)."""
    run = OfflineRun()
    run.decoder = Decoder(profile.inputs)
    run.pipeline = pipeline if pipeline is not None else Pipeline(profile, estimator)
    sink = ResultSink(run, on_result, keep_results, on_reference)
    with collector_paused():
        if use_worker(path, run.pipeline, parallel):
            process_parallel(Path(path), run, sink, start_s, end_s)
        else:
            process_serial(path, run, sink, start_s, end_s)
    return run


@contextmanager
def collector_paused() -> Iterator[None]:
    """Pause Python's cyclic garbage collector for the run. The offline loops make
    millions of small objects (messages, samples, results) and no reference cycles;
    the collector's passes over them and over a growing result list cost 5-20 % of
    the run and free nothing. Reference counting still frees everything as usual."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
