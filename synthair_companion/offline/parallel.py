"""The two-process offline path: a forked worker reads and decodes the log and runs the
pipeline's front (``SampleFront``: plausibility check, synchroniser, takeoff
detector, a function of the sample stream alone) and sends, in sample order, what
the filter side of ``feed`` sees (step inputs, velocity and pitot samples,
rejections); this process replays it on the filter and the monitors. The results
are those of feeding every sample here (the tests hold the two paths equal).
"""

from __future__ import annotations

import io
import multiprocessing
import pickle
import sys
import traceback
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

from synthair_companion.core import samples as S
from synthair_companion.core.pipeline import Pipeline, SampleFront, plausible
from synthair_companion.core.synchroniser import StepInputs
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.tlog import TlogStats, prepare_scan
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline.decoding import iter_sample_batches
from synthair_companion.offline.serial import OfflineRun, ResultSink, process_serial

try:
    import fcntl
except ImportError:  # pragma: no cover - not on this platform
    fcntl = None

#: Logs at least this large [bytes] go through the worker process (auto mode): below,
#: starting it costs more than it saves (a 25 Hz flight logs about 10 kB/s).
PARALLEL_MIN_BYTES = 1_500_000


def use_worker(path: str | Path | bytes, pipe: object, parallel: bool | None) -> bool:
    """Whether ``process_tlog`` takes this path (its ``parallel`` argument)."""
    if parallel is False or isinstance(path, bytes | bytearray):
        return False
    if type(pipe) not in (Pipeline, MonitoredPipeline) or "feed" in vars(pipe):
        return False  # a pipeline we do not know to be front + filter side
    # fork: the worker starts with this process's decoder and front, at no cost (on
    # Linux only: macOS offers fork but its system libraries are not fork-safe)
    if not sys.platform.startswith("linux") or (
            "fork" not in multiprocessing.get_all_start_methods()):
        return False
    if parallel:
        return True
    try:
        return Path(path).stat().st_size >= PARALLEL_MIN_BYTES
    except OSError:
        return False  # the single-process path reports it


def _filter_side(pipe: Pipeline | MonitoredPipeline) -> Pipeline:
    return pipe.pipeline if isinstance(pipe, MonitoredPipeline) else pipe


#: Event tags (first item of each event tuple the worker sends).
_STEP, _VELOCITY, _PITOT, _WIND, _REJECTED = range(5)


class _FrontRun:
    """The worker's loop: runs the front on every decoded sample and turns each batch
    into the events the filter side of ``feed`` (and ``process_tlog``) needs, in
    order. The common sample types take a direct path; any other object takes the
    general one (the order of checks ``feed`` has)."""

    #: sample types that only update the front (no event unless rejected)
    _QUIET = frozenset((S.AttitudeSample, S.RpmSample, S.SkewSample, S.AirSample,
                        S.AltitudeSample, S.LandedSample))

    def __init__(self, front: SampleFront):
        self.front = front
        #: the first sample's record time minus its relative time; the last relative time
        self.first: float | None = None
        self.rel = 0.0

    def events(self, batch: list[tuple[float, list[S.Sample]]]) -> list[tuple]:
        out: list[tuple] = []
        if not batch:
            return out
        if self.first is None:
            rel, samples = batch[0]
            self.first = samples[0].rx_s - rel
        append = out.append
        front = self.front
        sync, takeoff = front.sync, front.takeoff
        imu_sample, feed = sync.imu_sample, front.feed
        quiet = self._QUIET
        for _, samples in batch:
            for s in samples:
                t = type(s)
                if t is S.ImuSample:
                    if not plausible(s):
                        append(_REJECTED_EVENT)
                        continue
                    inputs = imu_sample(s)
                    if inputs is not None:
                        append((_STEP, inputs, takeoff.in_air, sync.last_velocity))
                elif t in quiet:
                    if plausible(s):
                        feed(s)
                    else:
                        append(_REJECTED_EVENT)
                else:
                    self._general(s, append)
        self.rel = batch[-1][0]
        return out

    def _general(self, s: S.Sample, append: Callable[[tuple], None]) -> None:
        if isinstance(s, S.ReferenceWindSample):
            append((_WIND, s.wind_ned_mps))
            return
        if not plausible(s):
            append(_REJECTED_EVENT)
            return
        if isinstance(s, S.VelocitySample):
            append((_VELOCITY, s))
        inputs = self.front.feed(s)
        if isinstance(s, S.PitotSample):
            append((_PITOT, s, self.front.takeoff.near_ground))
        if inputs is not None:
            front = self.front
            append((_STEP, inputs, front.takeoff.in_air, front.sync.last_velocity))


_REJECTED_EVENT = (_REJECTED,)


def _worker_main(conn, buf: bytes, decoder: Decoder, front: SampleFront,
                 start_s: float | None, end_s: float | None) -> None:
    """The worker process (forked: it starts with this process's decoder and front,
    and with the collector paused). Sends one message per decoded batch."""
    try:
        stats = TlogStats()
        loop = _FrontRun(front)
        for batch in iter_sample_batches(buf, decoder, stats, start_s, end_s):
            events = loop.events(batch)
            if events:
                conn.send_bytes(_dumps(events))
        conn.send_bytes(_dumps(("end", decoder, stats, front, loop.first, loop.rel)))
    except BaseException:  # noqa: BLE001 (reported to the parent, which raises)
        try:
            conn.send_bytes(_dumps(("error", traceback.format_exc())))
        except Exception:  # noqa: BLE001, S110 (the parent then sees the pipe close)
            pass
    finally:
        conn.close()


def process_parallel(path: Path, run: OfflineRun, sink: ResultSink,
                      start_s: float | None, end_s: float | None) -> None:
    buf = path.read_bytes()  # here, so a missing file raises as on the other path
    prepare_scan(run.decoder.wanted_ids)  # once per process, inherited by its workers
    pipe = run.pipeline
    filt = _filter_side(pipe)
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    _widen(recv)
    proc = ctx.Process(target=_worker_main, name="synthair-decode", daemon=True,
                       args=(send, buf, run.decoder, filt.front, start_s, end_s))
    try:
        proc.start()
    except OSError:
        recv.close()
        send.close()
        process_serial(buf, run, sink, start_s, end_s)
        return
    send.close()
    run.parallel = True
    end = None
    try:
        end = _consume(recv, pipe, filt, sink)
    finally:
        recv.close()
        if end is None:  # this side failed or stopped: the worker has no reader now
            proc.kill()
        proc.join(timeout=10.0)  # it exits once it has sent its last message
        if proc.is_alive():
            proc.kill()
            proc.join()
    _, run.decoder, run.tlog, filt.front, first, rel = end
    run.log_start_rx_s = first
    run.log_end_rx_s = (first + rel) if first is not None else None


#: Pipe buffer for the worker's batches [bytes] (Linux; the default is 64 kB, one
#: batch): where the filter is cheap (on the ground, before takeoff) or the decoding
#: is (few messages), the side ahead can run on by some twenty batches.
PIPE_BYTES = 1 << 20


def _widen(conn) -> None:
    """Ask for a ``PIPE_BYTES`` pipe buffer (best effort: the system may refuse)."""
    setpipe = getattr(fcntl, "F_SETPIPE_SZ", None) if fcntl is not None else None
    if setpipe is None:
        return
    try:
        fcntl.fcntl(conn.fileno(), setpipe, PIPE_BYTES)
    except OSError:
        pass


def _consume(recv, pipe: Pipeline | MonitoredPipeline, filt: Pipeline,
             sink: ResultSink) -> tuple:
    """Replay the worker's events on the filter side until its final message."""
    monitored = isinstance(pipe, MonitoredPipeline)
    step = pipe.step
    velocity_seen = pipe.velocity_seen if monitored else None
    pitot_seen = pipe.pitot_seen if monitored else None
    counters = filt.counters
    add, on_result, full = sink.add, sink.on_result, sink.full
    loads = pickle.loads
    while True:
        try:
            msg = loads(recv.recv_bytes())
        except EOFError:
            raise RuntimeError("offline decode worker exited without a result") from None
        if isinstance(msg, tuple):
            if msg[0] == "error":
                raise RuntimeError(f"offline decode worker failed:\n{msg[1]}")
            return msg
        for ev in msg:
            tag = ev[0]
            if tag == _STEP:
                res = step(ev[1], ev[2], ev[3])
                if res is not None:
                    if full:
                        add(res, ev[3])
                    elif on_result is not None:
                        on_result(res)
            elif tag == _VELOCITY:
                if velocity_seen is not None:
                    velocity_seen(ev[1])
            elif tag == _PITOT:
                if pitot_seen is not None:
                    pitot_seen(ev[1], ev[2])
            elif tag == _WIND:
                sink.ref_wind = ev[1]
            else:
                counters.rejected_samples += 1


# ------------------------------------------------------------------- event pickling
def _field_reducer(cls: type) -> Callable[[Any], tuple]:
    """Pickle a (frozen, slotted) dataclass as ``cls(*fields)``: the default for
    frozen slotted dataclasses (a state dict set field by field) costs about three
    times as much to load, and loading is on the filter process's clock."""
    getters = [f.name for f in fields(cls)]
    src = "def reduce(o):\n    return cls, (" + "".join(f"o.{n}, " for n in getters) + ")\n"
    ns: dict[str, Any] = {"cls": cls}
    exec(src, ns)  # noqa: S102 (source built from the dataclass' own field names)
    return ns["reduce"]


_REDUCERS: dict[type, Callable[[Any], tuple]] = {
    cls: _field_reducer(cls)
    for cls in (S.ImuSample, S.AttitudeSample, S.VelocitySample, S.PitotSample,
                S.RpmSample, S.SkewSample, S.AirSample, S.AltitudeSample, S.LandedSample,
                S.ReferenceWindSample, StepInputs)
}


class _EventPickler(pickle.Pickler):
    def reducer_override(self, obj: Any) -> Any:
        r = _REDUCERS.get(type(obj))
        return r(obj) if r is not None else NotImplemented


def _dumps(obj: Any) -> bytes:
    f = io.BytesIO()
    _EventPickler(f, protocol=pickle.HIGHEST_PROTOCOL).dump(obj)
    return f.getvalue()
