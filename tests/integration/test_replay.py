"""``synthair replay``: frames byte for byte with scaled timing over loopback UDP and
TCP, stop/cancel mid-flight and restart, looping, the command line, and MAVSDK as an
independent GCS receiving our STATUSTEXT while a replayed autopilot HEARTBEAT is
present."""

from __future__ import annotations

import asyncio
import io
import socket
import statistics
import time
from pathlib import Path

import pytest
from conftest import ALFA
from udp_receiver import Receiver

from synthair_companion.cli import main as cli_main
from synthair_companion.commands.replay import (
    ReplayProgress,
    _ProgressPrinter,
    load_frames,
    replay,
)
from synthair_companion.links import open_link
from synthair_companion.mavlink.encode import OutputEncoder, Severity
from synthair_companion.mavlink.tlog import iter_tlog

LOG = ALFA


def expected_frames(start_s: float, end_s: float) -> list[tuple[float, bytes]]:
    recs = list(iter_tlog(LOG, keep_unknown=True))
    t_first = recs[0].rx_s
    return [(r.rx_s, bytes(r.raw)) for r in recs if start_s <= r.rx_s - t_first <= end_s]


def test_replay_sends_identical_frames_with_scaled_timing():
    rx = Receiver()
    speed, start, end = 10.0, 10.0, 14.0
    try:
        stats = asyncio.run(asyncio.wait_for(
            replay(LOG, f"udpout:127.0.0.1:{rx.port}", speed, start_s=start, end_s=end), 10))
        time.sleep(0.1)
    finally:
        rx.close()
    exp = expected_frames(start, end)
    assert len(exp) > 500
    assert stats.frames == len(exp) and stats.dropped == 0 and stats.loops == 1
    assert [d for _, d in rx.got] == [raw for _, raw in exp]  # byte for byte, in order
    # timing: arrival offsets against (t_record - t_first) / speed, around their median
    # (the first frame leaves at once, the next ones on the schedule: a constant lag of a
    # few ms on a loaded machine is not a timing error)
    a0, r0 = rx.got[0][0], exp[0][0]
    off = [(a - a0) - (r - r0) / speed for (a, _), (r, _) in zip(rx.got, exp, strict=True)]
    lag = statistics.median(off)
    err = sorted(abs(d - lag) for d in off)
    p95 = err[int(0.95 * len(err))]
    print(f"replay timing: lag {lag * 1e3:.2f} ms, error median "
          f"{statistics.median(err) * 1e3:.2f} ms, p95 {p95 * 1e3:.2f} ms, "
          f"max {err[-1] * 1e3:.2f} ms over {len(err)} frames")
    # bounds with room for a loaded 2-core machine (typical: 0.5 / 1-4 / 5 ms)
    assert abs(lag) < 0.05
    assert statistics.median(err) < 0.003
    assert p95 < 0.010
    assert err[-1] < 0.10
    span = (exp[-1][0] - exp[0][0]) / speed
    assert (rx.got[-1][0] - a0) == pytest.approx(span, abs=0.05)


def test_replay_over_tcp_to_a_tcpin_link():
    async def main():
        got = []
        server = open_link("tcpin:127.0.0.1:0", on_message=got.append)
        await server.start()
        port = server.local_address[1]
        stats = await replay(LOG, f"tcp:127.0.0.1:{port}", speed=50.0, start_s=0.0, end_s=2.0)
        end = time.monotonic() + 2
        while len(got) < stats.frames and time.monotonic() < end:
            await asyncio.sleep(0.01)
        await server.close()
        return stats, got

    stats, got = asyncio.run(asyncio.wait_for(main(), 10))
    exp = [raw for _, raw in load_frames(LOG, 0.0, 2.0)[0]]
    assert stats.frames == len(exp)
    assert [rx.raw for rx in got] == exp


def test_stop_cancel_and_restart_mid_flight():
    rx = Receiver()

    async def main():
        url = f"udpout:127.0.0.1:{rx.port}"
        stop = asyncio.Event()
        task = asyncio.create_task(replay(LOG, url, speed=1.0, stop=stop))
        end = time.monotonic() + 3
        while len(rx.got) < 50 and time.monotonic() < end:
            await asyncio.sleep(0.01)
        t = time.monotonic()
        stop.set()
        stats = await asyncio.wait_for(task, 1.0)
        stop_latency = time.monotonic() - t
        assert stats.interrupted and stats.frames >= 50
        # killed: cancel a running replay, then start a new one at once
        task2 = asyncio.create_task(replay(LOG, url, speed=1.0))
        await asyncio.sleep(0.3)
        task2.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task2
        n_before = await rx.settled()  # the cancelled run's last datagrams read too
        stats3 = await replay(LOG, url, speed=20.0, start_s=0.0, end_s=1.0)
        assert await rx.settled() == n_before + stats3.frames
        return stop_latency

    try:
        latency = asyncio.run(asyncio.wait_for(main(), 15))
    finally:
        rx.close()
    assert latency < 0.2
    # the three runs came from three different source ports (fresh links each time)


def test_loop_starts_over():
    rx = Receiver()
    passes: list[ReplayProgress] = []

    async def main():
        stop = asyncio.Event()

        def on_progress(p: ReplayProgress) -> None:
            passes.append(p)
            if p.loops >= 2:
                stop.set()

        return await replay(LOG, f"udpout:127.0.0.1:{rx.port}", speed=40.0, loop=True,
                            start_s=5.0, end_s=6.0, stop=stop, progress=on_progress,
                            progress_interval_s=0.01)

    try:
        stats = asyncio.run(asyncio.wait_for(main(), 10))
        time.sleep(0.05)
    finally:
        rx.close()
    one = [raw for _, raw in load_frames(LOG, 5.0, 6.0)[0]]
    assert stats.loops >= 2 and stats.interrupted
    got = [d for _, d in rx.got]
    assert got[: 2 * len(one)] == one + one
    assert passes[-1].done


def test_progress_printer_tty_and_plain():
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty, plain = Tty(), io.StringIO()
    for stream in (tty, plain):
        pr = _ProgressPrinter(stream, every_s=10.0)
        for k in range(5):
            pr(ReplayProgress(k * 10.0, 50.0, k * 100, 0, k * 1.0, 4.0, 0.0))
        pr(ReplayProgress(50.0, 50.0, 500, 1, 12.0, 4.0, 0.0, done=True))
    assert tty.getvalue().count("\r") == 6 and tty.getvalue().endswith("\n")
    lines = plain.getvalue().splitlines()
    assert len(lines) == 2 and "100.0 %" in lines[-1] and "\r" not in plain.getvalue()


def test_command_line(capsys):
    rx = Receiver()
    try:
        rc = cli_main(["replay", str(LOG), "--to", f"udpout:127.0.0.1:{rx.port}",
                       "--speed", "100", "--start", "1", "--end", "3"])
        time.sleep(0.05)
    finally:
        rx.close()
    err = capsys.readouterr().err
    assert rc == 0
    assert "replay done" in err
    assert len(rx.got) == len(load_frames(LOG, 1.0, 3.0)[0])
    for argv in (
        ["replay", "/nonexistent.tlog"],
        ["replay", str(LOG), "--speed", "0"],
        ["replay", str(LOG), "--to", "bogus:1:2"],
        ["replay", str(LOG), "--start", "5", "--end", "2"],
    ):
        assert cli_main(argv) == 2
        assert "error" in capsys.readouterr().err


def test_mavsdk_receives_our_statustext_from_a_replayed_vehicle():
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.telemetry import StatusTextType, TelemetryAsync

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    text = "PITOT FAIL: residual -9.8 m/s for 0.3 s, using synthetic ASPD 21.4"

    async def main():
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            stop = asyncio.Event()
            source = asyncio.create_task(
                replay(LOG, f"udpout:127.0.0.1:{port}", speed=1.0, stop=stop))
            ours = open_link(f"udpout:127.0.0.1:{port}", src_system=1)  # vehicle's sysid
            await ours.start()
            try:
                system = await m.first_autopilot(timeout_s=10.0)
                assert system is not None and await system.get_system_id() == 1
                tel = TelemetryAsync(system)
                queue: asyncio.Queue = asyncio.Queue()

                async def listen():
                    async for st in tel.subscribe_status_text():
                        queue.put_nowait((time.monotonic(), st))

                listener = asyncio.create_task(listen())
                enc = OutputEncoder()
                # messages sent before the subscription is live are lost: say hello
                # until one arrives
                for _ in range(50):
                    ours.send_messages(enc.statustext(Severity.INFO, "synthair hello"))
                    try:
                        await asyncio.wait_for(queue.get(), 0.1)
                        break
                    except TimeoutError:
                        pass
                else:
                    raise AssertionError("MAVSDK never reported a STATUSTEXT")
                while not queue.empty():
                    queue.get_nowait()
                # now one long (chunked) CRITICAL text, timed from send to callback
                t_sent = time.monotonic()
                ours.send_messages(enc.statustext(Severity.CRITICAL, text))
                while True:
                    t_got, st = await asyncio.wait_for(queue.get(), 2.0)
                    if st.text == text:
                        break
                listener.cancel()
                assert st.type == StatusTextType.CRITICAL
                return t_got - t_sent
            finally:
                stop.set()
                await source
                await ours.close()

    latency = asyncio.run(asyncio.wait_for(main(), 30))
    print(f"MAVSDK STATUSTEXT send-to-callback latency {latency * 1e3:.2f} ms")
    assert latency < 0.5


def test_load_frames_fast_path_and_damaged_file_fallback(tmp_path):
    frames, stats = load_frames(LOG)
    ref = [(r.rx_s, bytes(r.raw)) for r in iter_tlog(LOG, keep_unknown=True)]
    assert frames == ref and stats.records == len(ref)
    data = LOG.read_bytes()
    cut = 8 + len(ref[0][1]) + 8 + len(ref[1][1])  # after two records
    damaged = tmp_path / "damaged.tlog"
    damaged.write_bytes(data[:cut] + b"\x00\x01garbage" + data[cut:])
    frames2, stats2 = load_frames(damaged, 0.0, 10.0)
    assert stats2.resyncs >= 1  # the resynchronising reader took over
    assert [raw for _, raw in frames2] == [raw for t, raw in ref if t - ref[0][0] <= 10.0]


def test_replay_on_a_server_link_waits_for_its_first_peer():
    async def main():
        server = open_link("tcpin:127.0.0.1:0")
        await server.start()
        seen: list[ReplayProgress] = []
        task = asyncio.create_task(replay(LOG, speed=50.0, start_s=0.0, end_s=1.0, link=server,
                                          progress=seen.append))
        await asyncio.sleep(0.2)
        assert not task.done() and seen and seen[0].waiting_for == server.name
        reader, writer = await asyncio.open_connection(*server.local_address)
        stats = await asyncio.wait_for(task, 5)
        exp = b"".join(raw for _, raw in load_frames(LOG, 0.0, 1.0)[0])
        data = await asyncio.wait_for(reader.readexactly(len(exp)), 2)
        writer.close()
        await server.close()  # the caller's link: replay() left it open
        return stats, data, exp

    stats, data, exp = asyncio.run(asyncio.wait_for(main(), 10))
    assert data == exp  # nothing was lost while nobody listened
    assert stats.dropped == 0


def test_ctrl_c_stops_the_command_cleanly():
    import os
    import signal
    import subprocess
    import sys

    rx = Receiver()
    try:
        p = subprocess.Popen(
            [sys.executable, "-m", "synthair_companion", "replay", str(LOG),
             "--to", f"udpout:127.0.0.1:{rx.port}"],
            stderr=subprocess.PIPE, text=True, cwd=Path(__file__).resolve().parents[2],
        )
        end = time.monotonic() + 10
        while len(rx.got) < 20 and time.monotonic() < end and p.poll() is None:
            time.sleep(0.02)
        assert len(rx.got) >= 20
        os.kill(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=5)
    finally:
        rx.close()
    assert p.returncode == 0, err
    assert "replay stopped" in err and "Traceback" not in err
