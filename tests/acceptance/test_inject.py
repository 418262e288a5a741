"""``synthair inject``: the command line around the tlog rewriter."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ALFA

from synthair_companion.cli import main
from synthair_companion.core import samples as S
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.tlog import TlogStats, iter_tlog
from synthair_companion.settings.profile import load_profile

ROOT = Path(__file__).resolve().parents[2]


def _pitot_eas(path: Path) -> list[tuple[float, float]]:
    dec = Decoder(load_profile("kinematic").inputs)
    out, t0 = [], None
    for rec in iter_tlog(path, wanted_ids=Decoder.WANTED):
        t0 = rec.rx_s if t0 is None else t0
        for s in dec.decode(rec.msg, rec.rx_s):
            if isinstance(s, S.PitotSample):
                out.append((rec.rx_s - t0, s.eas_mps))
    return out


def test_inject_writes_the_faults_and_reports(tmp_path, capsys):
    out = tmp_path / "out.tlog"
    rc = main(["inject", str(ALFA), "--out", str(out), "--fault", "pitot-const@30:9/10",
               "--fault", "gnss-loss@60:4", "--seed", "5"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "pitot-const on pitot from 30 s to 40 s" in text
    assert "gnss-loss on gnss from 60 s to 64 s" in text
    assert "changed: SCALED_PRESSURE" in text and "dropped: GLOBAL_POSITION_INT" in text
    assert "pitot ratio: 1.8980 (AIRSPEED_AUTOCAL)" in text and f"wrote {out}" in text
    st = TlogStats()
    n = sum(1 for _ in iter_tlog(out, st, keep_unknown=True))
    assert st.bad_frames == 0 and n == st.records
    eas = _pitot_eas(out)
    # the decoder's time origin is its first wanted record (a few ms after the file's
    # first record): stay clear of the edges
    assert all(abs(v - 9.0) < 1e-3 for t, v in eas if 30.1 <= t < 39.9)
    healthy = dict(_pitot_eas(ALFA))
    assert all(v == healthy[t] for t, v in eas if t < 29.9 or t >= 40.1)


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--fault", "pitot-drop@x"], "not a number"),
        (["--fault", "pitot-melt@3"], "unknown kind"),
        (["--fault", "pitot-ramp@3"], "needs :PARAM"),
        (["--fault", "pitot-drop@3", "--ratio", "-2"], "--ratio"),
    ],
)
def test_inject_bad_usage_exits_2(tmp_path, capsys, argv, words):
    rc = main(["inject", str(ALFA), "--out", str(tmp_path / "o.tlog"), *argv])
    assert rc == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1  # one line
    assert not (tmp_path / "o.tlog").exists()


def test_inject_missing_input_and_same_output(tmp_path, capsys):
    assert main(["inject", str(tmp_path / "nope.tlog"), "--out", str(tmp_path / "o.tlog"),
                 "--fault", "pitot-drop@1"]) == 2
    assert "no such file" in capsys.readouterr().err
    src = tmp_path / "in.tlog"
    src.write_bytes(ALFA.read_bytes()[:100_000])
    assert main(["inject", str(src), "--out", str(src), "--fault", "pitot-drop@1"]) == 2
    assert "--out must differ" in capsys.readouterr().err


def test_inject_requires_a_fault(tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["inject", str(ALFA), "--out", str(tmp_path / "o.tlog")])
    assert exc.value.code == 2


def test_inject_as_a_process(tmp_path):
    out = tmp_path / "o.tlog"
    p = subprocess.run(
        [sys.executable, "-m", "synthair_companion", "inject", str(ALFA), "--out", str(out),
         "--fault", "pitot-drop@100"],
        capture_output=True, text=True, cwd=ROOT, timeout=60,
    )
    assert p.returncode == 0, p.stderr
    assert "changed: SCALED_PRESSURE" in p.stdout
    eas = _pitot_eas(out)
    assert all(v == 0.0 for t, v in eas if t >= 100.1) and any(v > 10 for t, v in eas)
