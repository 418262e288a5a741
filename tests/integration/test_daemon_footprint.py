"""The daemon is light enough for a companion computer (issue 15).

- ``synthair run``'s start-up (the configuration, ``Daemon(...)`` and the kernel
  warm-up its ``start`` runs) imports neither matplotlib nor jsbsim for any shipped
  configuration; numba, llvmlite and scipy only where the kernels run under numba's
  JIT (compiled ahead of time, ``make``'s default, they are not imported);
- under systemd's ``MemoryDenyWriteExecute=yes`` (the shipped unit; here the kernel's
  ``PR_SET_MDWE``, the same refusal) numba is not imported at all, and the kernels run
  compiled ahead of time where that module is built;
- the daemon as the unit runs it, flown against the live built-in simulator, peaks
  below 120 MB of RSS (VmHWM; docs/performance.md), with the kernels compiled ahead
  of time where they are built.

Each check runs in a fresh interpreter: this test process has long imported everything.
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config"

#: Imported by no daemon configuration (evaluation plots, the JSBSim simulator).
NEVER = ("matplotlib", "jsbsim", "pandas")
#: What the numba import brings (and the root of scipy, which numba imports; not
#: scipy.linalg, which numba's target is started without: compiled._usable_njit).
WITH_NUMBA = ("numba", "llvmlite", "scipy")
RSS_LIMIT_BYTES = 120e6

#: Run before the command: the kernel's memory-deny-write-execute for this process and
#: what it starts (what MemoryDenyWriteExecute=yes enforces by a seccomp filter).
_MDWE = """
import ctypes, sys
if ctypes.CDLL(None, use_errno=True).prctl(65, 1, 0, 0, 0) != 0:  # PR_SET_MDWE
    sys.exit(77)
"""

#: The start-up of ``synthair run`` up to the links (commands/run.py, Daemon.start).
_STARTUP = """
import argparse, json, sys
from synthair_companion.commands import run as R
p = argparse.ArgumentParser()
R.add_arguments(p)
args = p.parse_args(sys.argv[1:])
profile, cfg = R.build_config(args)
from synthair_companion.service.daemon import Daemon
from synthair_companion.service.warmup import prime_compiled_paths
Daemon(profile, cfg, estimator=args.estimator)
prime_compiled_paths()
from synthair_companion.compiled import KERNELS
print(json.dumps({"kernels": KERNELS, "modules": sorted(sys.modules)}))
"""

#: ``synthair run``, then its peak RSS and whether it stepped, as the last line.
_RUN = """
import json, sys
from synthair_companion.cli import main
rc = main(sys.argv[1:])
st = {l.split(":")[0]: int(l.split()[1]) for l in open("/proc/self/status")
      if l.startswith(("VmHWM", "VmRSS"))}
print(json.dumps({"rc": rc, "hwm_kB": st["VmHWM"], "rss_kB": st["VmRSS"]}))
"""

CONFIGS = [None, "vsqp-service.toml", "vsqp.toml", "quadplane.toml",
           "ardupilot-quadplane-sitl.toml", "c172.toml"]


def _mdwe_available() -> bool:
    return subprocess.run([sys.executable, "-c", _MDWE]).returncode == 0


def _python(code: str, args: list[str], *, mdwe: bool, timeout: float = 120.0,
            **kw) -> subprocess.CompletedProcess:
    if mdwe and not _mdwe_available():
        pytest.skip("no PR_SET_MDWE here (Linux >= 6.3): cannot deny W+X memory")
    return subprocess.run([sys.executable, "-c", (_MDWE if mdwe else "") + code, *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=timeout, **kw)


def _startup(config: str | None, mdwe: bool) -> dict:
    args = ["--no-zenoh"] + (["--config", str(CONFIG / config)] if config else [])
    proc = _python(_STARTUP, args, mdwe=mdwe)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1])


@pytest.mark.concurrent
@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c or "default")
def test_startup_imports_no_plotting_or_jsbsim(config):
    out = _startup(config, mdwe=False)
    unwanted = set(NEVER) if out["kernels"] == "jit" else set(NEVER + WITH_NUMBA)
    assert not {m.split(".")[0] for m in out["modules"]} & unwanted
    assert "scipy.linalg" not in out["modules"]


@pytest.mark.concurrent
@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c or "default")
def test_startup_under_memory_deny_write_execute_imports_no_numba(config):
    out = _startup(config, mdwe=True)
    assert out["kernels"] == ("aot" if _aot_built() else "plain")
    assert not {m.split(".")[0] for m in out["modules"]} & set(NEVER + WITH_NUMBA)


def _aot_built() -> bool:
    from synthair_companion.kernels_build import built_module

    return built_module() is not None


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_daemon_peak_rss_as_the_unit_runs_it_against_the_live_simulator():
    """The VSQP force-model service (the heaviest shipped configuration) for 10 s
    against the built-in simulator at 4x (40 s of flight: takeoff, hover, the
    start of the transition; every input, the filter and the monitors running)."""
    port = _free_udp_port()
    sim = subprocess.Popen(
        [sys.executable, "-m", "synthair_companion", "sim", "vsqp-transition", "--udp",
         f"udpout:127.0.0.1:{port}", "--speed", "4", "--quiet"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        proc = _python(_RUN, ["run", "--config", str(CONFIG / "vsqp-service.toml"),
                              "--mavlink", f"udpin:127.0.0.1:{port}", "--no-zenoh",
                              "--duration", "10"], mdwe=True)
    finally:
        sim.terminate()
        sim.wait(timeout=10)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.splitlines()[-1])
    assert out["rc"] == 0
    steps = re.search(r"stopped: \d+ messages, (\d+) steps", proc.stderr)
    assert steps and int(steps.group(1)) > 500, proc.stderr[-2000:]  # 25 Hz x 40 s
    if _aot_built():
        assert "kernels: compiled ahead of time" in proc.stderr, proc.stderr[-2000:]
    assert out["hwm_kB"] * 1024 < RSS_LIMIT_BYTES, out
