"""`synthair evaluate` writes a summary, the events and a real PNG plot."""

from __future__ import annotations

from synthair_companion.cli import main
from synthair_companion.sim import SimConfig, simulate_to_files


def test_evaluate_on_a_simulated_flight_with_a_fault(tmp_path, capsys):
    tlog, truth = tmp_path / "f.tlog", tmp_path / "f.csv"
    simulate_to_files(SimConfig("vsqp-transition", seed=3,
                                faults=("pitot-drop@100",)), tlog, truth)
    rep = tmp_path / "report"
    assert main(["evaluate", str(tlog), "--truth", str(truth), "--profile", "vsqp",
                 "--report", str(rep)]) == 0
    out = capsys.readouterr().out
    for phase in ("hover", "transition", "forward", "overall"):
        assert f"{phase}: RMS" in out
    assert "pitot_fault detected" in out
    png = (rep / "airdata.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000
    assert '"kind":"pitot_fault"' in (rep / "events.jsonl").read_text()
