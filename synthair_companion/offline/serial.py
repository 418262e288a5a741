"""The single-process offline path (every sample through ``pipeline.feed``, as the
daemon feeds them) and what both paths fill: :class:`OfflineRun` and the
:class:`ResultSink` each step result goes to.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from synthair_companion.core import samples as S
from synthair_companion.core.pipeline import Pipeline, StepResult
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.tlog import TlogStats
from synthair_companion.offline.decoding import iter_sample_batches


@dataclass
class OfflineRun:
    """Everything a processed log produced."""

    results: list[StepResult] = field(default_factory=list)
    #: The autopilot's own wind estimate at each result (None before the first WIND).
    reference_wind: list[tuple[float, float, float] | None] = field(default_factory=list)
    #: The ground velocity used for the reference synthetic airspeed at each result.
    ground_velocity: list[tuple[float, float, float] | None] = field(default_factory=list)
    log_start_rx_s: float | None = None
    log_end_rx_s: float | None = None
    tlog: TlogStats = field(default_factory=TlogStats)
    decoder: Decoder | None = None
    pipeline: Pipeline | None = None
    #: the log was decoded in a worker process (the two-process path)
    parallel: bool = False


class ResultSink:
    """Where each step result goes (callback, kept lists), for both paths."""

    def __init__(self, run: OfflineRun, on_result: Callable[[StepResult], None] | None,
                 keep: bool, on_reference: Callable[..., None] | None = None):
        self.run = run
        self.on_result = on_result
        self.on_reference = on_reference
        #: ``add`` must see every result (else the parallel path calls on_result alone)
        self.full = keep or on_reference is not None
        self.keep = keep
        self.ref_wind: tuple[float, float, float] | None = None

    def add(self, res: StepResult, last_velocity: S.VelocitySample | None) -> None:
        if self.on_result is not None:
            self.on_result(res)
        if self.on_reference is not None:
            self.on_reference(res, self.ref_wind,
                              last_velocity.vel_ned_mps if last_velocity is not None else None)
        if self.keep:
            run = self.run
            run.results.append(res)
            run.reference_wind.append(self.ref_wind)
            run.ground_velocity.append(
                last_velocity.vel_ned_mps if last_velocity is not None else None)


def process_serial(path: str | Path | bytes, run: OfflineRun, sink: ResultSink,
                    start_s: float | None, end_s: float | None) -> None:
    """Every sample through ``pipeline.feed`` in this process (the daemon's path)."""
    pipe = run.pipeline
    feed = pipe.feed
    first = None
    rel = 0.0
    for batch in iter_sample_batches(path, run.decoder, run.tlog, start_s, end_s):
        if not batch:
            continue
        if first is None:
            rel, samples = batch[0]
            first = samples[0].rx_s - rel
        for _, samples in batch:
            for s in samples:
                if isinstance(s, S.ReferenceWindSample):
                    sink.ref_wind = s.wind_ned_mps
                    continue
                res = feed(s)
                if res is not None:
                    sink.add(res, pipe.sync.last_velocity)
        rel = batch[-1][0]
    run.log_start_rx_s = first
    run.log_end_rx_s = (first + rel) if first is not None else None
