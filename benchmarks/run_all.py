"""`make bench`: every benchmark, one after the other (none of them runs in `make test`)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHES = [
    ("core: filter step and process throughput", ["bench_core.py", "--hour"]),
    ("simulator: one hour of flight", ["bench_sim.py"]),
    ("daemon: datagram-in to AIRSPEED-out latency", ["bench_latency.py"]),
    ("zenoh: publish-to-receive latency", ["bench_zenoh.py"]),
    ("daemon: memory and CPU against the live simulator", ["bench_footprint.py"]),
    ("detection times: ours vs ArduPilot and PX4", ["../tools/detection_table.py"]),
    ("false alarms per hour and stage on 40 h of healthy simulated flight",
     ["bench_false_alarms.py"]),
    ("pitot events on the ground, every scenario, seeds 1-12", ["bench_ground_verdicts.py"]),
    ("model-input faults isolated, not blamed on the pitot, seeds 1-24",
     ["bench_isolation.py"]),
    ("the same with each airframe identified by `synthair fit`",
     ["bench_isolation.py", "--fitted", "--faults", "rpm-zero@120/10", "skew-stuck@60"]),
    ("`synthair fit` on 12 simulated airframes, judged on another flight of each",
     ["../tools/fit_accuracy.py", "--jobs", "2"]),
    ("hostile input: the real flight at 4x under attack, against issue 18's budget",
     ["../tools/hostile.py"]),
]


def main() -> int:
    failed = 0
    for title, (script, *args) in BENCHES:
        path = HERE / script
        if not path.exists():
            continue
        print(f"\n=== {title} ===", flush=True)
        rc = subprocess.call([sys.executable, str(path), *args])
        failed += rc != 0
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
