"""Bad inputs and outputs on every command (issue 18): exit code 2 and one line on
stderr naming the path and the reason, never a traceback, and no output file left
behind. Outputs it cannot write (a directory, a missing directory, a filesystem that
takes no new file), inputs with nothing usable (empty, a PNG, random bytes, frames but
no filter step), a fault onset past the end of the log; replay of a log whose clock
jumps (every good frame sent, in file order, and the skipped ones counted);
check-config's signing key and rate bounds.

In-process through ``cli.main`` (an exception escaping it fails the test, so "no
traceback" holds there too), plus one real process per kind of failure."""

from __future__ import annotations

import asyncio
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from udp_receiver import Receiver

from synthair_companion.cli import main
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.mavlink.tlog import iter_tlog, scan_frames

pytestmark = pytest.mark.concurrent

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
#: a valid log for the output checks (which come before any work on it)
LOG = DATA / "vsqp_transition_seed3_3440-3560s.tlog"
#: a filesystem that takes no new file (Linux)
PROC = Path("/proc/synthair-bad-output.csv")


def _png() -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data)))

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 1, 1, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\x00\x00")) + chunk(b"IEND", b""))


@pytest.fixture(scope="module")
def bad_logs(tmp_path_factory) -> dict[str, Path]:
    """Inputs with nothing usable: no MAVLink frame at all, or frames (HEARTBEAT and
    SYS_STATUS of a real flight) but no filter step."""
    d = tmp_path_factory.mktemp("bad_logs")
    no_step = b"".join(
        struct.pack(">Q", round(r.rx_s * 1e6)) + r.raw
        for r in iter_tlog(LOG, wanted_ids=frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT,
                                                      mavlink.MAVLINK_MSG_ID_SYS_STATUS})))
    files = {"empty": b"", "png": _png(),
             "random": np.random.default_rng(18).bytes(20_000), "no-step": no_step}
    out = {}
    for name, data in files.items():
        out[name] = d / f"{name}.tlog"
        out[name].write_bytes(data)
    assert scan_frames(out["random"]).records == 0
    assert scan_frames(out["no-step"]).records > 100
    return out


def _fails(capsys, argv: list[str], *named: object) -> str:
    """``synthair argv`` exits 2 with one line on stderr naming each of ``named``."""
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for n in named:
        assert str(n) in err, err
    return err


def _leftovers(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


# ------------------------------------------------------------------------ inputs
LOG_COMMANDS = {
    "process": lambda log, out: ["process", log, "--out", out / "o.csv", "--events",
                                 out / "o.jsonl", "--quiet"],
    "evaluate": lambda log, out: ["evaluate", log, "--report", out / "report"],
    "thresholds": lambda log, out: ["thresholds", log, "--out", out / "t.toml"],
    "fit": lambda log, out: ["fit", log, "--profile", "fixedwing", "--out", out / "f.toml"],
    "inject": lambda log, out: ["inject", log, "--out", out / "i.tlog", "--fault",
                                "pitot-drop@1"],
    "replay": lambda log, out: ["replay", log, "--to", "udpout:127.0.0.1:9", "--quiet"],
}
#: a log of frames without a filter step is still a log to rewrite or to replay
NEEDS_A_STEP = ("process", "evaluate", "thresholds", "fit")
INPUT_CASES = [(c, k) for c in LOG_COMMANDS for k in ("empty", "png", "random", "no-step")
               if k != "no-step" or c in NEEDS_A_STEP]


@pytest.mark.parametrize(("command", "kind"), INPUT_CASES,
                         ids=[f"{c}-{k}" for c, k in INPUT_CASES])
def test_an_input_with_nothing_usable(command, kind, bad_logs, tmp_path, capsys):
    log = bad_logs[kind]
    err = _fails(capsys, LOG_COMMANDS[command](log, tmp_path), log)
    assert ("no filter step" if kind == "no-step" else "no MAVLink frames") in err
    assert _leftovers(tmp_path) == []


def test_inject_refuses_an_onset_past_the_end_of_the_log(tmp_path, capsys):
    out = tmp_path / "i.tlog"
    err = _fails(capsys, ["inject", LOG, "--out", out, "--fault", "pitot-drop@5",
                          "--fault", "pitot-drop@500"], LOG, "pitot-drop@500")
    assert "past the end" in err and "120.0 s" in err
    assert _leftovers(tmp_path) == []


# ------------------------------------------------------------------------ outputs
OUTPUTS = [
    ("process", "--out", ["process", LOG, "--quiet", "--out", "{}"]),
    ("process", "--events", ["process", LOG, "--quiet", "--out", "{tmp}/o.csv",
                             "--events", "{}"]),
    ("evaluate", "--report", ["evaluate", LOG, "--report", "{}"]),
    ("thresholds", "--out", ["thresholds", LOG, "--out", "{}"]),
    ("fit", "--out", ["fit", LOG, "--profile", "fixedwing", "--out", "{}"]),
    ("sim", "--out", ["sim", "vsqp-transition", "--duration", "5", "--quiet", "--out", "{}"]),
    ("sim", "--truth", ["sim", "vsqp-transition", "--duration", "5", "--quiet", "--out",
                        "{tmp}/s.tlog", "--truth", "{}"]),
    ("inject", "--out", ["inject", LOG, "--fault", "pitot-drop@5", "--out", "{}"]),
    ("run", "--record", ["run", "--no-zenoh", "--mavlink", "udpin:127.0.0.1:0",
                         "--duration", "1", "--record", "{}"]),
    ("run", "--events", ["run", "--no-zenoh", "--mavlink", "udpin:127.0.0.1:0",
                         "--duration", "1", "--events", "{}"]),
]


@pytest.mark.parametrize("where", ["a directory", "no such directory", "read-only"])
@pytest.mark.parametrize(("command", "option", "argv"), OUTPUTS,
                         ids=[f"{c}{o}" for c, o, _ in OUTPUTS])
def test_an_output_it_cannot_write(command, option, argv, where, tmp_path, capsys):
    d = tmp_path / "d"
    d.mkdir()
    if where == "a directory":
        # a directory is where evaluate's report goes: a file is what it cannot use
        bad = tmp_path / "file" if option == "--report" else d
        if option == "--report":
            bad.write_text("x")
        reason = "is not a directory" if option == "--report" else "is a directory"
    elif where == "no such directory":
        bad, reason = tmp_path / "no-such-dir" / "x.out", "does not exist"
    else:
        bad, reason = PROC, "cannot create"
    before = _leftovers(tmp_path)
    args = [a if not isinstance(a, str) else a.replace("{tmp}", str(d)).replace("{}", str(bad))
            for a in argv]
    err = _fails(capsys, args, option, bad, reason)
    assert "must differ" not in err
    assert _leftovers(tmp_path) == before and _leftovers(d) == []
    assert not (tmp_path / "no-such-dir").exists() and not PROC.exists()


def test_an_output_must_not_overwrite_the_input(tmp_path, capsys):
    log = tmp_path / "in.tlog"
    log.write_bytes(LOG.read_bytes()[:200_000])
    for argv in (["process", log, "--out", log], ["thresholds", log, "--out", log],
                 ["fit", log, "--profile", "fixedwing", "--out", log],
                 ["process", log, "--out", tmp_path / "o.csv", "--events",
                  tmp_path / "o.csv"]):
        _fails(capsys, argv, "must differ")
    assert _leftovers(tmp_path) == ["in.tlog"]


def test_a_real_process_prints_one_line_and_no_traceback(bad_logs, tmp_path):
    """The cases as a user meets them: the console script's stderr and exit code."""
    cases = [
        (["process", bad_logs["png"], "--out", tmp_path / "o.csv"], bad_logs["png"]),
        (["sim", "vsqp-transition", "--out", tmp_path, "--quiet"], tmp_path),
        (["run", "--no-zenoh", "--record", PROC], PROC),
        (["replay", bad_logs["random"]], bad_logs["random"]),
    ]
    for argv, named in cases:
        r = subprocess.run([sys.executable, "-m", "synthair_companion", *map(str, argv)],
                           capture_output=True, text=True, cwd=ROOT, timeout=60)
        assert r.returncode == 2, (argv, r.stderr)
        assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
        assert str(named) in r.stderr
    assert _leftovers(tmp_path) == []


# ------------------------------------------------------------------------ replay
def test_replay_sends_every_good_frame_of_a_log_whose_clock_jumps(tmp_path, capsys):
    """The clock goes forward by 2 h, back by 10 years, one record is stamped 0 and a
    block steps 5 s back; one frame has a bad checksum, one an id the dialect does not
    know, and 11 bytes are no frame. Everything else leaves, in file order, and soon
    (no jump is waited for)."""
    scan = scan_frames(LOG)
    buf = LOG.read_bytes()
    recs = [(us, buf[o + 8 : o + 8 + n])
            for us, o, n in zip(scan.us[:1500], scan.offsets, scan.lengths, strict=False)]
    hour = 3_600_000_000
    out = []
    for i, (us, frame) in enumerate(recs):
        us += 2 * hour if i >= 300 else 0
        us -= 87_660 * hour if i >= 900 else 0
        us = 0 if i == 600 else us
        us -= 5_000_000 if 1000 <= i < 1010 else 0
        out.append((us, frame))
    good = [f for _, f in out]
    damaged = bytearray(out[100][1])
    damaged[-3] ^= 0xFF  # the checksum no longer matches
    out[100] = (out[100][0], bytes(damaged))
    unknown = bytes([0xFD, 1, 0, 0, 0, 1, 1, 0x39, 0x30, 0x00, 0x42, 0, 0])  # id 12345
    out.insert(201, (out[200][0], unknown))
    data = b"".join(struct.pack(">Q", us) + f for us, f in out)
    cut = sum(8 + len(f) for _, f in out[:400])
    log = tmp_path / "jumps.tlog"
    log.write_bytes(data[:cut] + b"\x00\x01garbage\xfe\xfe" + data[cut:])
    expected = good[:100] + good[101:]

    rx = Receiver()
    t = time.monotonic()
    try:
        rc = main(["replay", str(log), "--to", f"udpout:127.0.0.1:{rx.port}",
                   "--speed", "50", "--quiet"])
        asyncio.run(rx.settled())
    finally:
        rx.close()
    wall = time.monotonic() - t
    err = capsys.readouterr().err
    assert rc == 0, err
    assert [d for _, d in rx.got] == expected  # every good frame, in file order
    assert f"replay done: {len(expected)} frames" in err
    assert ("skipped 1 frame(s) with a bad checksum, 1 frame(s) of a message id the "
            "dialect does not know, 11 undecodable byte(s) in 1 place(s)") in err
    assert "sent without waiting" in err
    # 1500 records of a 25-50 Hz log are under a minute of flight: 1 s or so at x50
    assert wall < 5.0


# ------------------------------------------------------------------------ check-config
@pytest.mark.parametrize("key", [None, b"k" * 17])
def test_check_config_checks_the_signing_key_as_run_does(key, tmp_path, capsys):
    key_file = tmp_path / "mavlink.key"
    if key is not None:
        key_file.write_bytes(key)
    cfg = tmp_path / "service.toml"
    cfg.write_text(f'[mavlink]\nsigning_key_file = "{key_file}"\n')
    for command in ("check-config", "run"):
        argv = [command, cfg] if command == "check-config" else [command, "--config", cfg]
        err = _fails(capsys, argv, "mavlink.signing_key_file", key_file)
        assert ("No such file" if key is None else "32 bytes") in err
    key_file.write_bytes(bytes(range(32)))
    assert main(["check-config", str(cfg)]) == 0
    assert "valid" in capsys.readouterr().out


@pytest.mark.parametrize(("table", "setting"), [
    ("outputs", "airspeed_hz = 1e308"), ("outputs", "wind_hz = 1000"),
    ("outputs", "heartbeat_hz = 50"), ("outputs", "airspeed_hz = nan"),
    ("outputs", "msp_baud = 100000000"), ("zenoh", "health_hz = 1e9"),
    ("zenoh", "airdata_hz = 1e6"), ("streams", "rates = { RAW_IMU = 1e308 }"),
])
def test_rates_have_an_upper_bound(table, setting, tmp_path, capsys):
    cfg = tmp_path / "service.toml"
    cfg.write_text(f"[{table}]\n{setting}\n")
    field = f"{table}.{setting.split(' = ')[0]}"
    if table == "streams":
        field = "streams.rates.RAW_IMU"
    _fails(capsys, ["check-config", cfg], cfg, field, "less than or equal")


def test_profile_frequencies_have_an_upper_bound(tmp_path, capsys):
    prof = tmp_path / "p.toml"
    for setting in ("[filter]\nprefilter_hz = 1e308", "[filter]\nrate_hz = 1000",
                    "[noise]\nreference_rate_hz = 1e9"):
        prof.write_text(f'[vehicle]\nname = "x"\nmass_kg = 1.0\n{setting}\n')
        field = setting.replace("[", "").replace("]\n", ".").split(" = ")[0]
        _fails(capsys, ["check-config", prof], prof, field)
