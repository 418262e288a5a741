"""Compile every numba kernel before a live link starts (the "jit" choice of
``compiled.py``; kernels compiled ahead of time need no warm-up).

numba compiles a kernel at its first call (cached in ``__pycache__`` afterwards). On a
fresh install, or after an upgrade that changed a kernel, that first call costs
seconds per kernel (tens of seconds in all on a small companion computer), and a
daemon that compiled on its first filter steps would fall that far behind the
autopilot in flight. This runs the whole offline path (tlog scan, decode, synchroniser, the
compiled step, force model, innovation detectors, the pitot monitor, the CSV rows) once on a
few seconds of the built-in simulated VSQP flight, so every kernel the live path can
reach is compiled, with the argument types it will see, before the daemon reports
ready. About 1 s when the cache is warm. Once per process.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

_done = False

#: Simulated seconds: past the takeoff, so the filter, the force model and the
#: monitors all run.
PRIME_FLIGHT_S = 20.0


def prime_compiled_paths() -> float:
    """Run the offline pipeline once on a short simulated flight; seconds it took
    (0.0 when already done in this process, or when the kernels are not numba's JIT)."""
    global _done
    from synthair_companion.compiled import KERNELS

    if _done or KERNELS != "jit":
        return 0.0
    import io

    from synthair_companion.monitors.runner import MonitoredPipeline
    from synthair_companion.offline import process_tlog
    from synthair_companion.outputs.csv_writer import CsvWriter
    from synthair_companion.settings.profile import load_profile
    from synthair_companion.sim import SimConfig, simulate_to_files

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="synthair-warmup-") as tmp:
        log = Path(tmp) / "warmup.tlog"
        simulate_to_files(SimConfig("vsqp-transition", seed=1, duration_s=PRIME_FLIGHT_S),
                          log, None)
        prof = load_profile("vsqp")
        csv = CsvWriter(io.StringIO(), block_rows=1)  # the daemon's --record rows
        process_tlog(log, prof, "force-model", pipeline=MonitoredPipeline(prof, "force-model"),
                     keep_results=False, parallel=False, on_result=csv.write)
    _done = True
    return time.perf_counter() - t0
