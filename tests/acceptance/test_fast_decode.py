"""The offline decoding path reads exactly what the record iterators read.

``tlog.ScannedLog.apply_stats`` (the offline path's statistics, counted at the end)
against ``iter_tlog``'s (counted record by record), wherever the consumer stops, and
``offline.iter_sample_batches`` against the straightforward loop over
``iter_tlog_messages``: the same samples and statistics. (``fastdecode.BatchDecoder``
is held to pymavlink by tests/acceptance/test_tlog.py.) Also the pieces the worker
process relies on: a decoder survives pickling, and samples built by the fast
constructor are the dataclasses they were.
"""

from __future__ import annotations

import dataclasses
import inspect
import pickle

import numpy as np
import pytest
from conftest import ALFA, SITL_PLANE, SITL_QUADPLANE, SITL_VTOL

from synthair_companion.core import samples as S
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.tlog import (
    ScannedLog,
    TlogStats,
    iter_tlog,
    iter_tlog_messages,
)
from synthair_companion.offline import iter_sample_batches, iter_samples
from synthair_companion.settings.profile import load_profile


def _damaged(log, seed: int, size: int = 1_500_000) -> bytes:
    buf = bytearray(log.read_bytes()[:size])
    rng = np.random.default_rng(seed)
    for i in rng.integers(0, len(buf), 150):
        buf[int(i)] = int(rng.integers(256))
    buf[size // 2:size // 2] = b"\x00\xfe\x13garbage" * 5
    return bytes(buf)


@pytest.mark.parametrize("seed", [1, 2])
def test_statistics_wherever_the_consumer_stops(seed):
    buf = _damaged(ALFA, seed, 900_000)
    total = len(list(iter_tlog(buf, wanted_ids=Decoder.WANTED, fast=True)))
    chunk = ScannedLog.CHUNK
    for n in (0, 1, 37, chunk, chunk + 1, total // 3, total - 1, total):
        ref = TlogStats()
        it = iter_tlog(buf, ref, wanted_ids=Decoder.WANTED, fast=True)
        for _ in range(n):
            next(it)
        scanned = ScannedLog(buf, Decoder.WANTED)
        chunks = scanned.chunks()
        while n and scanned._latest.start + len(scanned._latest.ids) < n:
            next(chunks)  # the consumer has taken the chunk holding record n
        got = TlogStats()
        scanned.apply_stats(got, n, exhausted=False)
        assert got == ref, n
    ref = TlogStats()
    list(iter_tlog(buf, ref, wanted_ids=Decoder.WANTED, fast=True))
    scanned = ScannedLog(buf, Decoder.WANTED)
    got = TlogStats()
    scanned.apply_stats(got, 0, exhausted=True)
    assert got.records == ref.records and got.bad_frames == ref.bad_frames
    scanned = ScannedLog(buf, Decoder.WANTED)
    for _ in scanned.chunks():
        pass
    got = TlogStats()
    scanned.apply_stats(got, total, exhausted=True)
    assert got == ref and got.bad_frames > 10 and got.resyncs > 0
    assert list(got.by_type) == list(ref.by_type)  # first-seen order too


def _reference_samples(buf, profile, start_s=None, end_s=None):
    """The straightforward loop: every message of the record iterator, decoded."""
    dec, stats = Decoder(load_profile(profile).inputs), TlogStats()
    out, t0 = [], None
    for rx, msg in iter_tlog_messages(buf, stats, wanted_ids=dec.wanted_ids, fast=True):
        t0 = rx if t0 is None else t0
        rel = rx - t0
        if end_s is not None and rel > end_s:
            break
        samples = dec.decode(msg, rx)
        if start_s is None or rel >= start_s:
            out.extend((rel, s) for s in samples)
    return out, stats, dec.stats


@pytest.mark.parametrize("source,profile,window", [
    (SITL_PLANE, "kinematic", (None, None)),
    (SITL_QUADPLANE, "quadplane", (20.0, 90.0)),
    ("damaged", "kinematic", (None, 40.0)),
])
def test_sample_batches_equal_the_straightforward_loop(source, profile, window):
    buf = _damaged(SITL_PLANE, 5) if source == "damaged" else source.read_bytes()
    ref, ref_stats, ref_dec = _reference_samples(buf, profile, *window)
    dec, stats = Decoder(load_profile(profile).inputs), TlogStats()
    got = [(rel, s) for batch in iter_sample_batches(buf, dec, stats, *window)
           for rel, samples in batch for s in samples]
    assert got == ref and len(got) > 300
    assert stats == ref_stats and dec.stats == ref_dec
    dec2, stats2 = Decoder(load_profile(profile).inputs), TlogStats()
    assert list(iter_samples(buf, dec2, stats2, *window)) == ref and stats2 == ref_stats


def test_a_decoder_survives_pickling_mid_log():
    buf = SITL_PLANE.read_bytes()
    a = Decoder(load_profile("kinematic").inputs)
    msgs = [m for _, m in iter_tlog_messages(buf, wanted_ids=Decoder.WANTED, fast=True)]
    for m in msgs[:20_000]:
        a.decode(m, 1.0)
    b = pickle.loads(pickle.dumps(a))
    assert b.stats == a.stats and b.time_offset_s == a.time_offset_s
    for m in msgs[20_000:30_000]:
        assert a.decode(m, 2.0) == b.decode(m, 2.0)


@pytest.mark.parametrize("cls", [S.ImuSample, S.AttitudeSample, S.VelocitySample,
                                 S.PitotSample, S.RpmSample, S.SkewSample, S.AirSample,
                                 S.AltitudeSample, S.LandedSample, S.ReferenceWindSample])
def test_samples_are_still_frozen_dataclasses(cls):
    fs = dataclasses.fields(cls)
    params = list(inspect.signature(cls).parameters.values())
    assert [p.name for p in params] == [f.name for f in fs]
    assert [p.default for p in params] == [
        inspect.Parameter.empty if f.default is dataclasses.MISSING else f.default for f in fs]
    required = [1.0 if i < 2 else (1.0, 2.0, 3.0) for i, f in enumerate(fs)
                if f.default is dataclasses.MISSING]
    a = cls(*required)
    b = cls(**{f.name: v for f, v in zip(fs, required, strict=False)})
    assert a == b and hash(a) == hash(b) and repr(a) == repr(b)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.t_s = 2.0
    assert pickle.loads(pickle.dumps(a)) == a
    assert dataclasses.replace(a, t_s=5.0).t_s == 5.0
    with pytest.raises(TypeError):
        cls()


@pytest.mark.parametrize("profile", ["kinematic", "quadplane", "vsqp", "fixedwing"])
@pytest.mark.parametrize("log", [SITL_QUADPLANE, SITL_VTOL, ALFA])
def test_the_messages_a_profile_does_not_read_would_give_it_nothing(log, profile, monkeypatch):
    """A decoder skips the time-less message types none of its inputs names
    (Decoder._OPTIONAL): reading them all gives the very same samples and counters."""
    buf = log.read_bytes()[:3_000_000]
    inputs = load_profile(profile).inputs
    dec = Decoder(inputs)
    monkeypatch.setattr(Decoder, "_OPTIONAL", ())
    every = Decoder(inputs)
    assert every.wanted_ids == Decoder.WANTED
    msgs = list(iter_tlog_messages(buf, TlogStats(), wanted_ids=Decoder.WANTED, fast=True))
    got = [s for rx, m in msgs for s in dec.decode(m, rx)]
    ref = [s for rx, m in msgs for s in every.decode(m, rx)]
    assert got == ref and len(got) > 1000
    assert dec.stats == every.stats
