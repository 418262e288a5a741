"""Filter step time per estimator and end-to-end ``process`` throughput.

Measured as the service runs: under the systemd unit's MemoryDenyWriteExecute setting
(``deployed.py``; the shipped unit allows the compiled kernels). Targets on this 2-core
machine (issue 16): a monitored 25 Hz VSQP step at most 150 us median, and
``synthair process`` at least 8,000 steps/s end to end, command start included.

    .venv/bin/python benchmarks/bench_core.py [--hour]

``--hour`` also simulates a one-hour VSQP flight (about 40 s) and processes it.

``process`` runs on two cores for a log this large (``offline/``: the decoding and
the pipeline's front in a worker process); each throughput is the best of
``--repeat`` runs (the machine is shared), with the CPU time of this process and of
the worker per step, the load average and the machine's speed (a plain Python loop),
to tell contention and a slow host from cost.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from deployed import restrict_as_the_unit  # noqa: E402 (benchmarks/, beside this)

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
#: what the process runs under, as the installed unit would (before the imports below)
UNIT_MODE = restrict_as_the_unit() if __name__ == "__main__" else "as imported"

from synthair_companion.core import samples as S  # noqa: E402
from synthair_companion.core.pipeline import Pipeline  # noqa: E402
from synthair_companion.mavlink.decode import Decoder  # noqa: E402
from synthair_companion.mavlink.tlog import TlogStats  # noqa: E402
from synthair_companion.monitors.runner import MonitoredPipeline  # noqa: E402
from synthair_companion.offline import iter_samples, process_tlog  # noqa: E402
from synthair_companion.settings.profile import load_profile  # noqa: E402


def step_times(log: Path, profile: str, estimator: str, monitored: bool) -> list[float]:
    prof = load_profile(profile)
    samples = [s for _, s in iter_samples(log, Decoder(prof.inputs), TlogStats())]
    pipe = MonitoredPipeline(prof, estimator) if monitored else Pipeline(prof, estimator)
    out = []
    clock = time.perf_counter
    for s in samples:
        if isinstance(s, S.ImuSample):
            t = clock()
            r = pipe.feed(s)
            dt = clock() - t
            if r is not None:
                out.append(dt)
        else:
            pipe.feed(s)
    return out


def throughput(log: Path, profile: str, monitored: bool = True,
               parallel: bool | None = None) -> tuple[int, float, float, float]:
    """(steps, wall [s], CPU of this process [s], CPU of the worker process [s])."""
    prof = load_profile(profile)
    pipe = MonitoredPipeline(prof) if monitored else None
    _count.n = 0
    children = _children_cpu()
    cpu = time.process_time()
    t = time.perf_counter()
    process_tlog(log, prof, pipeline=pipe, keep_results=False, on_result=_count,
                 parallel=parallel)
    wall = time.perf_counter() - t
    return _count.n, wall, time.process_time() - cpu, _children_cpu() - children


def _count(_res) -> None:
    _count.n += 1


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def machine_speed_us() -> float:
    """This machine's speed right now: ``sum(range(10000))``, best of 5 [us] (310-330
    on the quiet days of the README's figures; shared hosts drift by half of that)."""
    import timeit

    return min(timeit.repeat("sum(range(10000))", number=200, repeat=5)) / 200 * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hour", action="store_true", help="also a one-hour simulated flight")
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs per log and of the command, the best reported (default 3)")
    args = ap.parse_args(argv)
    rows = []
    cases = [
        ("kinematic", "kinematic", DATA / "arduplane_sitl_plane_wind8.tlog"),
        ("quadplane", "force-model", DATA / "arduplane_sitl_quadplane_wind4.tlog"),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        from synthair_companion.sim import SimConfig, simulate_to_files

        vsqp_log = Path(tmp) / "vsqp.tlog"
        simulate_to_files(SimConfig("vsqp-transition", seed=1), vsqp_log, None)
        cases.append(("vsqp", "force-model", vsqp_log))
        print(f"configuration: {UNIT_MODE}")
        print("median time per 25 Hz filter step [us] (p90 in brackets)")
        print(f"{'profile':>10} {'estimator':>12} {'filter only':>14} {'with monitors':>15}")
        for prof, est, log in cases:
            a = sorted(step_times(log, prof, est, False))
            b = sorted(step_times(log, prof, est, True))
            rows.append((prof, est, statistics.median(a) * 1e6, statistics.median(b) * 1e6))
            pa, pb = a[int(0.9 * len(a))] * 1e6, b[int(0.9 * len(b))] * 1e6
            print(f"{prof:>10} {est:>12} {statistics.median(a) * 1e6:8.1f} ({pa:4.0f})"
                  f" {statistics.median(b) * 1e6:9.1f} ({pb:4.0f})")
        print("\nend-to-end `process` (decode + synchronise + filter + monitors)")
        logs = [("SITL plane, 346 s, 25 Hz", DATA / "arduplane_sitl_plane_wind8.tlog", "kinematic"),
                ("VSQP sim, 25 Hz", vsqp_log, "vsqp")]
        if args.hour:
            hour = Path(tmp) / "hour.tlog"
            print("  (simulating a one-hour VSQP flight...)", file=sys.stderr)
            simulate_to_files(SimConfig("vsqp-transition", seed=2, duration_s=3600.0), hour, None)
            logs.append(("VSQP sim, one hour", hour, "vsqp"))
        print(f"  (load average before: {os.getloadavg()[0]:.2f}; machine speed:"
              f" {machine_speed_us():.0f} us)")
        for name, log, prof in logs:
            runs = [throughput(log, prof) for _ in range(max(args.repeat, 1))]
            n, wall, cpu, worker = min(runs, key=lambda r: r[1])
            print(f"  {name:28s} {n:7d} steps in {wall:6.2f} s = {n / wall:7.0f} steps/s"
                  f"  (CPU per step: {cpu / n * 1e6:4.0f} us here,"
                  f" {worker / n * 1e6:4.0f} us worker)")
        print(f"  (load average after: {os.getloadavg()[0]:.2f})")
        # what a user types: the whole command, interpreter start and the CSV and
        # events files included
        commands = [("SITL plane, 346 s", DATA / "arduplane_sitl_plane_wind8.tlog", "kinematic")]
        if args.hour:
            commands.append(("VSQP sim, one hour", hour, "vsqp"))
        for name, log, prof in commands:
            out = Path(tmp) / "cmd.csv"
            cmd = [sys.executable, "-m", "synthair_companion", "process", str(log),
                   "--profile", prof, "--out", str(out),
                   "--events", str(Path(tmp) / "cmd.jsonl"), "--quiet"]
            walls = []
            for _ in range(max(args.repeat, 1)):
                t = time.perf_counter()
                subprocess.run(cmd, check=True)
                walls.append(time.perf_counter() - t)
            with open(out) as fh:
                n = sum(1 for _ in fh) - 1
            best = min(walls)
            print(f"  `synthair process --out CSV --events JSONL`, {name}: {n} rows in"
                  f" {best:.2f} s = {n / best:.0f} steps/s (runs: "
                  + ", ".join(f"{w:.2f}" for w in walls) + " s)")
        print(f"  (machine speed after: {machine_speed_us():.0f} us)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
