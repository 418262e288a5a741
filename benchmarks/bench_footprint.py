"""The daemon's memory and CPU against the live built-in simulator (issue 15).

Target: under 120 MB of RSS (VmHWM) for the daemon as the shipped unit runs it
(``MemoryDenyWriteExecute=yes``, the kernels compiled ahead of time; docs/deployment.md).
``synthair sim SCENARIO --udp udpout:...`` streams a simulated autopilot in real time;
``synthair run --mavlink udpin:... --no-zenoh --duration S`` flies against it; this
process reads the daemon's /proc/PID/status (VmHWM, VmRSS) and /proc/PID/stat
(utime + stime) four times a second until it exits.

    .venv/bin/python benchmarks/bench_footprint.py [--duration 60] [--only NAME]

Each case runs three ways: as the unit runs it (MemoryDenyWriteExecute=yes, emulated by
the kernel's PR_SET_MDWE, Linux >= 6.3, which refuses executable memory the same way;
the kernels compiled ahead of time where ``synthair kernels --build`` built them);
under numba's JIT (``SYNTHAIR_KERNELS=jit``, a drop-in with MemoryDenyWriteExecute=no);
and as plain Python (``SYNTHAIR_KERNELS=plain``). CPU is given from 20 s after start
(start-up and warm-up excluded) to the end, as % of one core and CPU seconds per
simulated hour (real time: one simulated second per wall second), and over the whole
run.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")
STEADY_FROM_S = 20.0

#: name -> (simulator scenario, `synthair run` arguments)
CASES = {
    "default": ("fixedwing-straight", []),
    "vsqp-service": ("vsqp-transition", ["--config", str(ROOT / "config" / "vsqp-service.toml")]),
}

#: PR_SET_MDWE(PR_MDWE_REFUSE_EXEC_GAIN), then the command (inherited across exec).
_MDWE = ("import ctypes, os, sys\n"
         "if ctypes.CDLL(None, use_errno=True).prctl(65, 1, 0, 0, 0) != 0:\n"
         "    sys.exit('PR_SET_MDWE unavailable (Linux >= 6.3)')\n"
         "os.execv(sys.executable, [sys.executable, *sys.argv[1:]])\n")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def _status_kb(pid: int) -> dict[str, int]:
    return {line.split(":")[0]: int(line.split()[1])
            for line in Path(f"/proc/{pid}/status").read_text().splitlines()
            if line.startswith(("VmHWM", "VmRSS"))}


def measure(scenario: str, run_args: list[str], duration: float, mdwe: bool,
            kernels: str = "auto") -> dict:
    port = _free_udp_port()
    sim = subprocess.Popen(
        [sys.executable, "-m", "synthair_companion", "sim", scenario, "--udp",
         f"udpout:127.0.0.1:{port}", "--duration", str(duration + 600), "--quiet"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pre = [sys.executable, "-c", _MDWE] if mdwe else [sys.executable]
    t0 = time.monotonic()
    daemon = subprocess.Popen(
        [*pre, "-m", "synthair_companion", "run", "--mavlink", f"udpin:127.0.0.1:{port}",
         "--no-zenoh", "--duration", str(duration), *run_args],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "SYNTHAIR_KERNELS": kernels})
    last: dict = {}
    steady_start = None
    try:
        while daemon.poll() is None:
            try:
                sample = dict(_status_kb(daemon.pid), cpu=_cpu_s(daemon.pid),
                              t=time.monotonic() - t0)
            except (OSError, IndexError, ValueError):  # gone
                break
            if "VmHWM" not in sample:  # exited, not yet reaped: no memory left to read
                break
            last = sample
            if steady_start is None and sample["t"] >= STEADY_FROM_S:
                steady_start = sample
            time.sleep(0.25)
        err = daemon.communicate()[1]
    finally:
        sim.terminate()
        sim.wait()
    if daemon.returncode != 0 or steady_start is None:
        raise SystemExit(f"daemon failed (exit {daemon.returncode}):\n{err[-2000:]}")
    steady = (last["cpu"] - steady_start["cpu"]) / (last["t"] - steady_start["t"])
    stopped = next((ln for ln in err.splitlines() if "stopped:" in ln), "")
    return {"hwm_mb": last["VmHWM"] * 1024 / 1e6, "rss_mb": last["VmRSS"] * 1024 / 1e6,
            "steady_core": steady, "cpu_s": last["cpu"], "wall_s": last["t"],
            "kernels": ("aot" if "kernels: compiled ahead of time" in err else
                        "jit" if "kernels: compiled by numba" in err else
                        "plain" if "kernels: plain" in err else "?"),
            "stopped": stopped.split(": ", 2)[-1]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="daemon run [s] (> 20)")
    ap.add_argument("--only", choices=CASES, help="one case (default: all)")
    args = ap.parse_args()
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; "
          f"daemon --duration {args.duration:g} s against the simulator at 1x")
    print(f"{'case':14s} {'mode':9s} {'VmHWM MB':>9s} {'VmRSS MB':>9s} {'% core':>7s} "
          f"{'CPU s/sim h':>12s} {'CPU s (all)':>12s}")
    worst_unit = 0.0
    for name, (scenario, run_args) in CASES.items():
        if args.only and name != args.only:
            continue
        for mdwe, kernels in ((True, "auto"), (False, "jit"), (True, "plain")):
            r = measure(scenario, run_args, args.duration, mdwe, kernels)
            mode = r["kernels"] + (" MDWE" if mdwe else "")
            print(f"{name:14s} {mode:9s} {r['hwm_mb']:9.1f} {r['rss_mb']:9.1f} "
                  f"{100 * r['steady_core']:7.2f} {3600 * r['steady_core']:12.0f} "
                  f"{r['cpu_s']:9.2f}/{r['wall_s']:.0f}s   ({r['stopped']})", flush=True)
            if kernels == "auto":
                worst_unit = max(worst_unit, r["hwm_mb"])
    print(f"as the unit runs it (MemoryDenyWriteExecute=yes): peak {worst_unit:.1f} MB, "
          f"target < 120 MB: {'met' if worst_unit < 120 else 'NOT met'}")
    return 0 if worst_unit < 120 else 1


if __name__ == "__main__":
    sys.exit(main())
