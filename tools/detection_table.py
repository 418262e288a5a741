"""Detection time of injected pitot faults on the shared real flight: ours against
re-implementations of ArduPilot's and PX4's published pitot checks (issue 3).

    .venv/bin/python tools/detection_table.py [--onsets 30 45 60 75 90 100] [--markdown]
        [--config FILE]

``--config``: a service config TOML whose ``[monitors]`` replace our defaults (for
instance what ``synthair thresholds`` proposes); the estimator stays ``kinematic``.

"synthair" is our ``failed`` stage (the action), "suspect" the first warning of either
stage (a fault that fails at once is also its first warning).

Faults are written into the tlog with ``synthair_companion.faults.rewrite_tlog`` (valid
CRCs), then every check runs on the same rewritten log. Times are seconds from the fault
onset to the first "detected"; "-" means not detected before the log ends (132 s) or
the engine failure (116.3 s), which the comparison stops at. The peers get the wind of
our pitot-free estimator, so a failing pitot cannot corrupt their wind (peers.py).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from peers import (  # tools/peers.py, beside this script
    ArduPilotAirspeedHealth,
    Px4AirspeedValidator,
    peer_steps_from_run,
    run_peers,
)

from synthair_companion.faults import parse_fault, rewrite_tlog
from synthair_companion.mavlink.tlog import iter_tlog
from synthair_companion.monitors.config import MonitorsSection
from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from synthair_companion.settings.service import load_config

ROOT = Path(__file__).resolve().parents[1]
ALFA = ROOT / "tests" / "data" / "alfa_carbonz_2018-07-18_engine_failure.tlog"
END_S = 116.3
FAULTS = (
    ("drop to 0", "pitot-drop@{t}"),
    ("constant 8 m/s", "pitot-const@{t}:8"),
    ("ramp -2.5 m/s^2", "pitot-ramp@{t}:-2.5"),
    ("drift -0.1 m/s^2", "pitot-ramp@{t}:-0.1"),
    ("frozen", "pitot-frozen@{t}"),
)


def detect(log: Path, onset: float, t0: float,
           monitors: MonitorsSection | None = None) -> dict[str, float | None]:
    prof = load_profile("kinematic")
    mp = MonitoredPipeline(prof, cfg=monitors)
    run = process_tlog(log, prof, end_s=END_S, pipeline=mp)
    def first(stages: tuple[str, ...]) -> float | None:
        return next((e.t_s - t0 - onset for e in mp.events
                     if e.kind == "pitot_fault" and e.state == "detected"
                     and e.stage in stages and e.t_s - t0 >= onset - 1e-3), None)
    peers = run_peers(peer_steps_from_run(run),
                      [ArduPilotAirspeedHealth(), ArduPilotAirspeedHealth(skip_nonpositive=False),
                       Px4AirspeedValidator()])
    rel = {k: (v - t0 - onset if v is not None and v - t0 >= onset - 1e-3 else None)
           for k, v in peers.first_detection_s.items()}
    names = list(rel)
    return {"synthair": first(("failed",)), "suspect": first(("suspect", "failed")),
            "ArduPilot": rel[names[0]],
            "ArduPilot*": rel[names[1]], "PX4": rel[names[2]]}


def fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--onsets", type=float, nargs="+", default=[30, 45, 60, 75, 90, 100])
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--config", type=Path,
                    help="service config TOML: its [monitors] replace the defaults")
    args = ap.parse_args(argv)
    monitors = load_config(args.config)[1].monitors if args.config else None
    t0 = next(iter_tlog(ALFA)).rx_s
    cols = ("synthair", "suspect", "ArduPilot", "ArduPilot*", "PX4")
    with tempfile.TemporaryDirectory() as tmp:
        healthy = detect(ALFA, 0.0, t0, monitors)
        print("healthy log, false alarms: " + ", ".join(
            f"{k} {'none' if v is None else f'at {v:.1f} s'}" for k, v in healthy.items()))
        head = "| fault | onset [s] | " + " | ".join(cols) + " |"
        print(head if args.markdown else head.replace("|", " "))
        if args.markdown:
            print("|---" * (len(cols) + 2) + "|")
        for name, spec in FAULTS:
            for onset in args.onsets:
                if "drift" in name and onset > 75:
                    continue  # the log ends before a slow drift grows large
                out = Path(tmp) / "f.tlog"
                rewrite_tlog(ALFA, out, [parse_fault(spec.format(t=onset))], seed=1)
                d = detect(out, onset, t0, monitors)
                row = f"| {name} | {onset:.0f} | " + " | ".join(fmt(d[c]) for c in cols) + " |"
                print(row if args.markdown else row.replace("|", " "), flush=True)
    print("ArduPilot* = ArduPilot without its 'airspeed <= 0 is not judged' early return "
          "(a blocked pitot reads noise around 0, not exactly 0)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
