"""The kernels compiled ahead of time (compiled.py, kernels_build.py): which module is
loaded, what it holds, and how a process chooses."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import pytest

from synthair_companion import compiled, kernels_build


def _choice(env_value: str) -> dict:
    code = ("import json, sys; import synthair_companion.compiled as c\n"
            "print(json.dumps({'kernels': c.KERNELS, 'numba': 'numba' in sys.modules}))")
    env = {**compiled.os.environ, compiled.KERNELS_ENV: env_value}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True, timeout=120)
    return json.loads(out.stdout.splitlines()[-1]) | {"stderr": out.stderr}


def _built() -> bool:
    return kernels_build.built_module() is not None


def test_the_module_is_named_by_the_sources_and_the_cpu():
    name = compiled.aot_module_name()
    assert name == f"_kernels_{compiled._sources_hash()}_{compiled._cpu_tag()}"
    assert compiled.aot_module_name("0123456789abcdef").startswith("_kernels_0123456789abcdef_")
    assert compiled.export_name("synthair_companion.core.ekf_step", "step") == \
        "core_ekf_step__step"


def test_plain_is_chosen_on_request_and_imports_no_numba():
    out = _choice("plain")
    assert out["kernels"] == "plain" and not out["numba"]


def test_an_unknown_choice_says_so_and_falls_back_to_auto():
    out = _choice("fast")
    assert "SYNTHAIR_KERNELS='fast' is not one of auto, jit, plain" in out["stderr"]
    assert out["kernels"] in ("aot", "jit", "plain")


def test_the_built_module_is_chosen_without_numba():
    if not _built():
        pytest.skip("the ahead-of-time module is not built here (synthair kernels --build)")
    out = _choice("auto")
    assert out == {"kernels": "aot", "numba": False, "stderr": ""}


def test_a_build_replaces_the_modules_of_older_sources(tmp_path):
    keep = "_kernels_aaaa_bbbb"
    for name in (keep + ".cpython-311-x86_64-linux-gnu.so", "_kernels_cccc_bbbb.so",
                 "_kernels_aaaa_dddd.so", "other.so"):
        (tmp_path / name).write_bytes(b"")
    stale = sorted(p.name for p in kernels_build.stale_modules(tmp_path, keep))
    assert stale == ["_kernels_aaaa_dddd.so", "_kernels_cccc_bbbb.so"]


def test_the_build_refuses_to_run_outside_the_jit():
    if compiled.KERNELS == "jit":
        pytest.skip("this process runs the JIT")
    with pytest.raises(RuntimeError, match="SYNTHAIR_KERNELS=jit"):
        kernels_build.build()


@pytest.mark.jit
def test_the_built_module_exports_every_entry_with_its_declared_types():
    """Every entry a kernel module registers (jit_together's ``entries``, compiled.entry)
    is in the module built from these sources; and the entries are the ones Python
    calls: the filter step, the pitot monitor, the detectors and the tlog scan."""
    if not _built():
        pytest.skip("the ahead-of-time module is not built here (synthair kernels --build)")
    kernels_build._import_kernel_modules()
    names = {f"{m}.{n}" for m, n in compiled.ENTRIES}
    assert {"synthair_companion.core.ekf_step.step",
            "synthair_companion.monitors.pitot_sample.sample",
            "synthair_companion.monitors.detector_kernel.update",
            "synthair_companion.mavlink.tlog_kernel.scan"} <= names
    module = importlib.import_module(f"synthair_companion.{compiled.aot_module_name()}")
    missing = [f"{m}.{n}" for m, n in compiled.ENTRIES
               if not callable(getattr(module, compiled.export_name(m, n), None))]
    assert missing == []


def test_the_kernels_command_says_how_they_run(capsys):
    from synthair_companion.cli import main

    assert main(["kernels"]) == 0
    out = capsys.readouterr().out
    assert f"kernels: {compiled.DESCRIPTION} ({compiled.KERNELS})" in out
    assert ("not built (synthair kernels --build)" in out) is not _built()
