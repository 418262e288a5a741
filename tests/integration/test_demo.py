"""``synthair demo`` (issue 7): simulator live on UDP loopback + daemon + Zenoh, a short
flight at high speed, in-process; Ctrl-C in a subprocess; bad usage. Loopback only,
every wait bounded."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from synthair_companion.cli import main

ROOT = Path(__file__).resolve().parents[2]
SYNTHAIR = Path(sys.executable).parent / "synthair"
#: A 120 s vsqp-transition (forward flight about 35-64 s) at 10x: 12 s of flight. (At
#: 20x a machine running slow, the simulator and the daemon sharing one interpreter,
#: lost a third of the frames to UDP: GNSS gaps, then GNSS alarms that suspend the pitot
#: verdicts, and the summary says so.)
SHORT = ["--speed", "10", "--duration", "120", "--fault", "pitot-ramp@45:-2.5/10"]


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """One short demo run in-process: (exit code, stdout, out dir, threads left)."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("demo")
    before = set(threading.enumerate())
    buf = io.StringIO()
    t0 = time.monotonic()
    with contextlib.redirect_stdout(buf):
        rc = main(["demo", *SHORT, "--out", str(out)])
    wall = time.monotonic() - t0
    time.sleep(0.2)
    left = [t for t in threading.enumerate() if t not in before and t.is_alive()]
    return rc, buf.getvalue(), out, left, wall


def test_demo_exits_0_and_prints_the_summary(demo_run):
    rc, text, out, left, wall = demo_run
    assert rc == 0, text
    assert wall < 40.0
    for needle in ("airspeed error against truth", "forward", "detection time",
                   "STATUSTEXT received", "PITOT FAIL", "Zenoh subscriber:", "demo.png"):
        assert needle in text, needle
    assert not left, [t.name for t in left]


def test_demo_summary_numbers_come_from_the_run(demo_run):
    rc, text, out, _, _ = demo_run
    s = json.loads((out / "summary.json").read_text())
    assert s["sim_time_reached_s"] == pytest.approx(120.0, abs=0.5)
    assert not s["interrupted"]
    for phase in ("hover", "transition", "forward", "overall"):
        row = s["phases"][phase]["synthetic"]
        assert row["n"] > 0 and math.isfinite(row["rms_mps"]), phase
        assert f"{row['rms_mps']:.2f}" in text
    assert s["phases"]["forward"]["synthetic"]["rms_mps"] < 3.0
    # the synthetic airspeed stays good while the pitot is blocked
    fw = s["pitot_fault_window"]
    assert fw["synthetic"]["rms_mps"] < 3.0 < fw["pitot"]["rms_mps"]
    (f,) = s["faults"]
    assert f["kind"] == "pitot_fault" and f["detected_s"] is not None
    assert 0.0 < f["detection_delay_s"] < 5.0
    assert f"detection time {f['detection_delay_s']:.2f} s" in text
    texts = [st["text"] for st in s["statustext"]]
    assert any(t.startswith("PITOT FAIL") for t in texts), texts
    crit = [st for st in s["statustext"] if st["text"].startswith("PITOT FAIL")]
    assert crit[0]["severity"] == "CRITICAL"
    assert s["daemon"]["statustext_sent"] >= len(s["statustext"]) >= 1
    assert s["zenoh"]["samples"] > 0 and s["zenoh"]["by_topic"].get("airdata", 0) > 100
    assert s["zenoh"]["by_topic"].get("events", 0) >= 1


def test_demo_writes_a_png_and_the_truth(demo_run):
    _, _, out, _, _ = demo_run
    png = out / "demo.png"
    assert png.is_file() and png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    truth = (out / "truth.csv").read_text().splitlines()
    assert truth[0].startswith("t_s,tas_true_mps") and len(truth) > 1000
    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    assert any(e["kind"] == "pitot_fault" and e["state"] == "detected" for e in events)


@pytest.mark.concurrent
@pytest.mark.parametrize("argv", [
    ["--speed", "0"],
    ["--no-fault", "--fault", "pitot-drop@100"],
    ["--fault", "pitot-melt@100"],
    ["--scenario", "nope"],
    ["--port", "70000"],
])
def test_demo_bad_usage_exits_2(argv, capsys):
    assert main(["demo", *argv]) == 2
    assert "synthair demo: error:" in capsys.readouterr().err


def test_ctrl_c_stops_cleanly_and_still_prints_the_summary(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([str(SYNTHAIR), "demo", "--speed", "10", "--no-fault",
                          "--out", str(tmp_path)], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # wait (bounded) until the flight runs: the status line on stderr shows it
        deadline = time.monotonic() + 20.0
        seen = ""
        while time.monotonic() < deadline:
            line = p.stderr.readline()
            seen += line
            if line.startswith("t ") and "synth" in line:
                break
        assert "synth" in seen, seen
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 130, err
    assert "interrupted" in out and "airspeed error against truth" in out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["interrupted"] and 0 < s["sim_time_reached_s"] < 200


def test_the_summary_warns_when_the_daemon_lost_frames(demo_run):
    """A machine that cannot keep up with --speed loses frames to UDP: said, with the
    count, and not said for this run (it received them all)."""
    from synthair_companion.demo.summary import format_summary

    _, text, out, _, _ = demo_run
    s = json.loads((out / "summary.json").read_text())
    assert "frames the simulator sent" not in text
    assert s["daemon"]["messages"] >= 0.95 * s["sim"]["frames_sent"]
    s["daemon"]["messages"] = s["sim"]["frames_sent"] // 2
    warned = format_summary(s, {}, 1.0, 10.0)
    assert "50 % lost" in warned and "keep up with 10x" in warned
