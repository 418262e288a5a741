"""``synthair replay LOG.tlog --to URL [--speed X] [--loop] [--start S] [--end S]``

Replays the frames of a tlog over a link (default ``udpout:127.0.0.1:14550``, where a
GCS or ``synthair run --mavlink udpin:127.0.0.1:14550`` listens) with the original
timing, byte for byte as recorded (one frame per datagram on UDP), in file order. Every
whole frame with a right checksum is sent; the rest (a bad checksum, a message id the
dialect does not know, bytes that are no frame) is skipped and counted in the summary.
Pacing (:func:`play_offsets`): the timeline follows the latest timestamp so far, so a
frame leaves ``(t_record - t_latest) / speed`` after the one before it; a frame
stamped earlier than the latest is sent without waiting, and one more than
:data:`MAX_WAIT_S` away either way (a clock reset, a pause in the log) too, the
timeline then following the new clock. ``--start``/``--end`` select seconds on that
timeline from the log's first record (as for ``synthair process``);
``--loop`` starts over at the end (the autopilot's ``time_boot_ms`` then goes back, as
after a reboot). Progress: a line updated in place on a terminal, a line every 10 s
otherwise. Ctrl-C (SIGINT) or SIGTERM stops cleanly and prints what was sent.

The core is :func:`replay`, an importable coroutine (daemon integration tests run it
in-process and cancel or ``stop`` it mid-flight).
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from synthair_companion.links import Link, LinkUrlError, open_link, parse_link_url
from synthair_companion.mavlink.tlog import FrameScan, scan_frames

DEFAULT_URL = "udpout:127.0.0.1:14550"
#: The longest wait between two frames [log s]. A log paused for longer (a GCS that lost
#: the link), or a clock set forward, plays on at once instead of going quiet for it.
MAX_WAIT_S = 60.0
#: Frames sent back to back before yielding to the loop when behind schedule (keeps the
#: loop responsive at high speed factors).
_BATCH = 64


@dataclass
class ReplayProgress:
    log_time_s: float  #: position in the selected window, log seconds
    log_duration_s: float  #: length of the selected window, log seconds
    frames: int  #: frames sent so far (all loops)
    loops: int  #: completed passes
    wall_s: float  #: wall time since the start
    speed: float
    lag_s: float  #: how late the last frame left against its schedule
    done: bool = False
    waiting_for: str | None = None  #: the link is not up yet (no peer/connection)


@dataclass
class ReplayStats:
    frames: int = 0  #: frames handed to the link
    bytes: int = 0
    dropped: int = 0  #: frames the link refused (down, buffer full)
    loops: int = 0  #: completed passes
    log_span_s: float = 0.0  #: log seconds of the selected window
    wall_s: float = 0.0
    max_lag_s: float = 0.0  #: worst lateness of a frame against its schedule
    interrupted: bool = False  #: stopped by ``stop`` before the end
    #: records of the file skipped (tlog.FrameScan): a bad checksum, an unknown message
    #: id; bytes that are no frame, and in how many places
    skipped_bad_crc: int = 0
    skipped_unknown_id: int = 0
    skipped_bytes: int = 0
    skipped_places: int = 0
    #: frames of the window sent without waiting: stamped before the latest timestamp,
    #: or more than MAX_WAIT_S from it (play_offsets)
    time_jumps: int = 0

    def skipped(self) -> str:
        """What was not sent and why, or "" when nothing was skipped."""
        parts = []
        if self.skipped_bad_crc:
            parts.append(f"{self.skipped_bad_crc} frame(s) with a bad checksum")
        if self.skipped_unknown_id:
            parts.append(f"{self.skipped_unknown_id} frame(s) of a message id the dialect "
                         "does not know")
        if self.skipped_bytes:
            parts.append(f"{self.skipped_bytes} undecodable byte(s) in "
                         f"{self.skipped_places} place(s)")
        return ", ".join(parts)


def play_offsets(times: Sequence[float]) -> tuple[list[float], int]:
    """Each record's offset [log s] on the replay's timeline from the first, and how
    many records were placed without waiting. The timeline advances by how far a
    timestamp passes the latest one so far; a timestamp before the latest adds nothing
    (a record out of order waits for nobody, and the ones after it wait only once
    their stamps pass the latest again), and one more than :data:`MAX_WAIT_S` from the
    latest either way adds nothing and becomes the latest (a clock set back or forward
    by a lot, or a paused log, neither stalls nor bursts the rest)."""
    out: list[float] = []
    jumps = 0
    pos = 0.0
    latest: float | None = None
    for t in times:
        if latest is None:
            latest = t
        dt = t - latest
        if abs(dt) > MAX_WAIT_S:
            latest = t
            jumps += 1
        elif dt > 0:
            pos += dt
            latest = t
        elif dt < 0:
            jumps += 1
        out.append(pos)
    return out, jumps


def load_frames(
    path: str | Path, start_s: float | None = None, end_s: float | None = None
) -> tuple[list[tuple[float, bytes]], FrameScan]:
    """``(rx_s, raw_frame)`` of the good records in the window, in file order, and the
    scan of the whole file (what it skipped). The window is ``start_s``..``end_s`` on
    the replay's timeline (:func:`play_offsets`) from the file's first good record."""
    buf = Path(path).read_bytes()
    scan = scan_frames(buf)
    times = [us * 1e-6 for us in scan.us]
    offsets, _ = play_offsets(times)
    lo = start_s if start_s is not None else float("-inf")
    hi = end_s if end_s is not None else float("inf")
    out = []
    for t, off, pos, flen in zip(times, offsets, scan.offsets, scan.lengths, strict=True):
        if off < lo:
            continue
        if off > hi:
            break
        out.append((t, buf[pos + 8 : pos + 8 + flen]))
    return out, scan


async def replay(
    path: str | Path,
    url: str = DEFAULT_URL,
    speed: float = 1.0,
    loop: bool = False,
    start_s: float | None = None,
    end_s: float | None = None,
    stop: asyncio.Event | None = None,
    progress: Callable[[ReplayProgress], None] | None = None,
    *,
    link: Link | None = None,
    progress_interval_s: float = 0.25,
    loaded: tuple[list[tuple[float, bytes]], FrameScan] | None = None,
) -> ReplayStats:
    """Replay ``path`` over ``url`` (or an already started ``link``) at ``speed``.

    The timeline starts once the link is up: at once for ``udpout:``, when connected
    for ``tcp:``/serial, when a peer has been heard for ``udpin:``/``tcpin:``.
    Returns when the window has been sent (never with ``loop``), when ``stop`` is set
    (``interrupted``), or raises ``CancelledError`` if cancelled; the link it opened is
    closed in every case. The tlog is read in a worker thread, so a large log does not
    stall the caller's event loop; ``loaded``: what ``load_frames(path, start_s,
    end_s)`` gave, when the caller has read it already.
    """
    if not speed > 0:
        raise ValueError(f"speed must be > 0: {speed}")
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise ValueError("end must be after start")
    if loaded is None:
        loaded = await asyncio.to_thread(load_frames, path, start_s, end_s)
    frames, scan = loaded
    offsets, jumps = play_offsets([t for t, _ in frames])
    stats = ReplayStats(skipped_bad_crc=scan.bad_crc, skipped_unknown_id=scan.unknown_id,
                        skipped_bytes=scan.skipped_bytes, skipped_places=scan.resyncs,
                        time_jumps=jumps)
    if not frames:
        return stats
    stats.log_span_s = offsets[-1]
    aio = asyncio.get_running_loop()
    own_link = link is None
    if link is None:
        link = open_link(url)
        await link.start()
    stop_waiter = asyncio.ensure_future(stop.wait()) if stop is not None else None
    wall_start = aio.time()
    next_progress = wall_start
    position = 0.0  # log seconds into the window of the last frame sent

    def report(rel: float, lag: float, done: bool = False, waiting: str | None = None) -> None:
        if progress is not None:
            progress(
                ReplayProgress(rel, stats.log_span_s, stats.frames, stats.loops,
                               aio.time() - wall_start, speed, lag, done, waiting)
            )

    try:
        # a tcp: link still connecting, a udpin:/tcpin: link nobody talked to yet: the
        # timeline starts when the link is up (like a vehicle powered on then)
        if not link.is_up:
            report(0.0, 0.0, waiting=link.name)
            while not link.is_up:
                if stop_waiter is not None:
                    await asyncio.wait({stop_waiter}, timeout=0.01)
                    if stop_waiter.done():
                        stats.interrupted = True
                        return stats
                else:
                    await asyncio.sleep(0.01)
            wall_start = aio.time()
        while True:
            wall0 = aio.time()
            i, n = 0, len(frames)
            lag = 0.0
            while i < n:
                if stop_waiter is not None and stop_waiter.done():
                    stats.interrupted = True
                    return stats
                target = wall0 + offsets[i] / speed
                now = aio.time()
                if target > now:
                    if stop_waiter is not None:
                        await asyncio.wait({stop_waiter}, timeout=target - now)
                        continue  # re-check stop, then send
                    await asyncio.sleep(target - now)
                    now = aio.time()
                sent = 0
                while i < n and sent < _BATCH:
                    raw = frames[i][1]
                    target = wall0 + offsets[i] / speed
                    if target > now:
                        break
                    position = offsets[i]
                    lag = now - target
                    if lag > stats.max_lag_s:
                        stats.max_lag_s = lag
                    if link.send(raw):
                        stats.frames += 1
                        stats.bytes += len(raw)
                    else:
                        stats.dropped += 1
                    i += 1
                    sent += 1
                if sent == _BATCH:
                    await asyncio.sleep(0)  # behind schedule: let the loop breathe
                if now >= next_progress:
                    next_progress = now + progress_interval_s
                    report(position, lag)
            stats.loops += 1
            if not loop:
                break
        return stats
    finally:
        stats.wall_s = aio.time() - wall_start
        if stop_waiter is not None and not stop_waiter.done():
            stop_waiter.cancel()
        if own_link:
            await link.close()
        report(position, 0.0, done=True)


# --- command line -------------------------------------------------------------------


EPILOG = f"""Every whole frame with a right checksum is sent, in file order; the summary
counts what was skipped (a bad checksum, an unknown message id, undecodable bytes).
Pacing: a frame leaves when its timestamp passes the latest one so far (scaled by
--speed). A frame stamped earlier than the latest is sent without waiting; so is one
more than {MAX_WAIT_S:g} s away from it either way (a clock reset, a pause in the log), the
timeline then following the new clock. --start and --end count seconds on that
timeline."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = EPILOG
    parser.add_argument("log", metavar="LOG.tlog", help="telemetry log to replay")
    parser.add_argument(
        "--to", dest="url", default=DEFAULT_URL, metavar="URL",
        help=f"link to send on: udpout:HOST:PORT, udpin:, tcp:, tcpin:, serial:DEV:BAUD "
        f"(default {DEFAULT_URL})",
    )
    parser.add_argument("--speed", type=float, default=1.0, metavar="X",
                        help="time scale: 2 plays twice as fast (default 1)")
    parser.add_argument("--loop", action="store_true", help="start over at the end")
    parser.add_argument("--start", type=float, default=None, metavar="S",
                        help="start S seconds after the log's first record (on the "
                        "timeline below)")
    parser.add_argument("--end", type=float, default=None, metavar="S",
                        help="stop S seconds after the log's first record (on the "
                        "timeline below)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


class _ProgressPrinter:
    """One line rewritten in place on a TTY, otherwise a line every ``every_s``."""

    def __init__(self, stream=sys.stderr, every_s: float = 10.0) -> None:
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.every_s = every_s
        self._last = -1e9

    def __call__(self, p: ReplayProgress) -> None:
        if p.waiting_for is not None:
            self.stream.write(f"replay: waiting for {p.waiting_for} to come up (a peer)\n")
            self.stream.flush()
            return
        pct = 100.0 * p.log_time_s / p.log_duration_s if p.log_duration_s > 0 else 100.0
        line = (
            f"replay {p.log_time_s:7.1f}/{p.log_duration_s:.1f} s ({pct:5.1f} %) "
            f"x{p.speed:g}  {p.frames} frames"
            + (f"  pass {p.loops + 1}" if p.loops and not p.done else "")
            + (f"  lag {p.lag_s * 1000:.0f} ms" if p.lag_s > 0.05 else "")
        )
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K" + ("\n" if p.done else ""))
            self.stream.flush()
        elif p.done or p.wall_s - self._last >= self.every_s:
            self._last = p.wall_s
            self.stream.write(line + "\n")
            self.stream.flush()


def run(args: argparse.Namespace) -> int:
    from synthair_companion.cli import UsageError, unusable_log
    from synthair_companion.service.signals import on_stop_signals

    path = Path(args.log)
    if not path.is_file():
        raise UsageError(f"{path}: no such file")
    if not args.speed > 0:
        raise UsageError(f"--speed must be > 0, got {args.speed}")
    for name in ("start", "end"):
        v = getattr(args, name)
        if v is not None and v < 0:
            raise UsageError(f"--{name} must be >= 0 s, got {v}")
    if args.start is not None and args.end is not None and args.end <= args.start:
        raise UsageError("--end must be after --start")
    try:
        parse_link_url(args.url)
    except LinkUrlError as exc:
        raise UsageError(f"--to: {exc}") from None
    loaded = load_frames(path, args.start, args.end)
    frames, scan = loaded
    if not scan.records:
        raise unusable_log(path, 0)
    if not frames:
        span = play_offsets([us * 1e-6 for us in scan.us])[0][-1]
        raise UsageError(f"{path}: no frame between --start and --end (the log spans "
                         f"{span:.1f} s)")
    printer = None if args.quiet else _ProgressPrinter()

    async def main() -> ReplayStats:
        stop = asyncio.Event()
        with on_stop_signals(stop.set):
            return await replay(path, args.url, args.speed, args.loop, args.start,
                                args.end, stop, printer, loaded=loaded)

    t = time.monotonic()
    try:
        stats = asyncio.run(main())
    except OSError as exc:
        print(f"synthair replay: error: {args.url}: {exc}", file=sys.stderr)
        return 1
    how = "stopped" if stats.interrupted else "done"
    skipped = stats.skipped()
    print(
        f"replay {how}: {stats.frames} frames ({stats.bytes} bytes) in "
        f"{time.monotonic() - t:.1f} s, {stats.loops} full pass(es)"
        + (f", {stats.dropped} dropped by the link" if stats.dropped else "")
        + (f"; skipped {skipped}" if skipped else "")
        + (f"; {stats.time_jumps} frame(s) sent without waiting (stamped before the "
           f"latest timestamp, or over {MAX_WAIT_S:g} s from it)" if stats.time_jumps else ""),
        file=sys.stderr,
    )
    return 0
