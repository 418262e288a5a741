"""A tlog decoded into samples for the offline loops: (log-relative record time,
samples) in the order they were logged, with the log's statistics.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from synthair_companion.core import samples as S
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.tlog import ScannedLog, TlogStats


def iter_samples(
    path: str | Path | bytes,
    decoder: Decoder,
    stats: TlogStats,
    start_s: float | None = None,
    end_s: float | None = None,
) -> Iterator[tuple[float, S.Sample]]:
    """(log-relative record time, sample) for every sample in [start_s, end_s].
    ``stats`` is complete when the iteration ends."""
    for batch in iter_sample_batches(path, decoder, stats, start_s, end_s):
        for rel, samples in batch:
            for s in samples:
                yield rel, s


def iter_sample_batches(
    path: str | Path | bytes,
    decoder: Decoder,
    stats: TlogStats,
    start_s: float | None = None,
    end_s: float | None = None,
) -> Iterator[list[tuple[float, list[S.Sample]]]]:
    """:func:`iter_samples` in lists of (log-relative record time, the samples of one
    message): the offline loops iterate over lists, as a generator step per sample
    costs more than some of the work per sample. ``stats`` is complete when the
    iteration ends (exhausted, or closed after ``end_s``)."""
    wanted = decoder.wanted_ids
    buf = path if isinstance(path, bytes | bytearray) else Path(path).read_bytes()
    scanned = ScannedLog(buf, wanted)
    used, exhausted = 0, False
    t0 = 0.0
    try:
        for a, us_l, msgs, _ in scanned.chunks():
            if a == 0:
                t0 = us_l[0] * 1e-6
            stop = False
            batch, used = _decode_chunk(us_l, msgs, t0, decoder, start_s, end_s)
            if used < len(msgs):
                stop = True
            used += a
            yield batch
            if stop:
                return
        exhausted = True
    finally:
        scanned.apply_stats(stats, used, exhausted)


def _decode_chunk(us_l: list[int], msgs: list, t0: float, decoder: Decoder,
                  start_s: float | None, end_s: float | None,
                  ) -> tuple[list[tuple[float, list[S.Sample]]], int]:
    """Decode one chunk of messages: (rel, samples) for each with samples in the
    window, and how many records were taken (fewer than all: ``end_s`` reached; the
    record past it counts, as in the record loop)."""
    decode = decoder.decode
    out = []
    append = out.append
    for j, msg in enumerate(msgs):
        rx_s = us_l[j] * 1e-6
        rel = rx_s - t0
        if end_s is not None and rel > end_s:
            return out, j + 1
        samples = decode(msg, rx_s)
        if samples and (start_s is None or rel >= start_s):
            append((rel, samples))
    return out, len(msgs)
