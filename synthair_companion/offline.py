"""Offline processing of a tlog through the one pipeline (what ``synthair process``,
``evaluate``, the benchmarks and the tests share)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from synthair_companion.core import samples as S
from synthair_companion.core.pipeline import Pipeline, StepResult
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.tlog import TlogStats, iter_tlog_messages
from synthair_companion.settings.profile import Profile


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


def iter_samples(
    path: str | Path | bytes,
    decoder: Decoder,
    stats: TlogStats,
    start_s: float | None = None,
    end_s: float | None = None,
) -> Iterator[tuple[float, S.Sample]]:
    """(log-relative record time, sample) for every sample in [start_s, end_s]."""
    t0 = None
    decode = decoder.decode
    for rx_s, msg in iter_tlog_messages(path, stats, wanted_ids=Decoder.WANTED, fast=True):
        if t0 is None:
            t0 = rx_s
        rel = rx_s - t0
        if end_s is not None and rel > end_s:
            break
        samples = decode(msg, rx_s)
        if start_s is not None and rel < start_s:
            continue
        for s in samples:
            yield rel, s


def process_tlog(
    path: str | Path | bytes,
    profile: Profile,
    estimator: str | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    on_result: Callable[[StepResult], None] | None = None,
    keep_results: bool = True,
    pipeline: Pipeline | None = None,
) -> OfflineRun:
    """Run the pipeline over a tlog as fast as possible. ``on_result`` sees each step
    as it is produced (monitors, CSV writers, progress) so a long log need not be kept
    in memory (``keep_results=False``)."""
    run = OfflineRun()
    decoder = Decoder(profile.inputs)
    pipe = pipeline if pipeline is not None else Pipeline(profile, estimator)
    run.decoder, run.pipeline = decoder, pipe
    ref_wind = None
    first = None
    rel = 0.0
    for rel, s in iter_samples(path, decoder, run.tlog, start_s, end_s):
        if first is None:
            first = s.rx_s - rel
        if isinstance(s, S.ReferenceWindSample):
            ref_wind = s.wind_ned_mps
            continue
        res = pipe.feed(s)
        if res is None:
            continue
        if on_result is not None:
            on_result(res)
        if keep_results:
            run.results.append(res)
            run.reference_wind.append(ref_wind)
            vel = pipe.sync.last_velocity
            run.ground_velocity.append(vel.vel_ned_mps if vel is not None else None)
    run.log_start_rx_s = first
    run.log_end_rx_s = (first + rel) if first is not None else None
    return run
