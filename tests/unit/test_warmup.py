"""The daemon compiles every numba kernel before its links start (service/warmup.py)."""

from __future__ import annotations

import importlib
import pkgutil

import pytest

import synthair_companion
from synthair_companion.service.warmup import prime_compiled_paths


def _dispatchers():
    from numba.core.registry import CPUDispatcher

    from synthair_companion.compiled import HELPERS

    found = {}
    for mod in pkgutil.walk_packages(synthair_companion.__path__, "synthair_companion."):
        if mod.name.endswith("__main__"):  # runs the command line when imported
            continue
        m = importlib.import_module(mod.name)
        for name, obj in vars(m).items():
            # entry kernels: the ones Python code calls (the private ones are called
            # from compiled code and compiled into their callers)
            if (isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == m.__name__
                    and not name.startswith("_") and obj not in HELPERS):
                found[f"{m.__name__}.{obj.py_func.__name__}"] = obj
    return found


@pytest.mark.jit
def test_priming_compiles_every_kernel_in_the_package():
    prime_compiled_paths()
    kernels = _dispatchers()
    # the filter step, the pitot monitor and the innovation detectors at least
    assert {"synthair_companion.core.ekf_step.step",
            "synthair_companion.monitors.pitot_sample.sample",
            "synthair_companion.monitors.detector_kernel.update"} <= set(kernels)
    missing = sorted(k for k, d in kernels.items() if not d.signatures)
    assert missing == [], f"not compiled by the warm-up: {missing}"
    assert prime_compiled_paths() == 0.0  # once per process
