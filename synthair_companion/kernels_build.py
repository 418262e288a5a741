"""Build the ahead-of-time kernel module from the one kernel source (``compiled.py``).

Each entry kernel (the ones Python calls: the filter step, the pitot monitor's sample,
the innovation detectors, the tlog scan, ...) is exported, with every helper it calls
compiled into it, by numba's ahead-of-time compiler (``numba.pycc``) into one extension
module, ``synthair_companion/_kernels_<sources hash>_<cpu tag>.<ext>``, for this
machine's CPU. The functions compiled are the very ones the JIT compiles
(``compiled.ENTRIES``, each with the argument types it declares at its
``jit_together``/``entry`` call): nothing is written twice, and the module is named by
the hash of the sources it came from and of the CPU's features, so a module of older
sources, or built for another CPU, is never loaded.

It needs numba and a C compiler with Python's headers at build time; the module it makes
needs neither (nor executable memory). Run it in the "jit" choice
(``SYNTHAIR_KERNELS=jit``): ``synthair kernels --build`` does so in a child process.
"""

from __future__ import annotations

import importlib
import os
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

from synthair_companion import compiled


def _import_kernel_modules() -> None:
    """Import every module compiled code comes from, so each registers its entries."""
    for path in compiled._kernel_sources():
        rel = path.relative_to(compiled.PACKAGE).with_suffix("")
        parts = [p for p in rel.parts if p != "__init__"]
        importlib.import_module(".".join(["synthair_companion", *parts]))


def built_module(directory: Path = compiled.PACKAGE) -> Path | None:
    """The module built for the current sources and this CPU, if there is one."""
    return next(iter(sorted(directory.glob(compiled.aot_module_name() + ".*"))), None)


def stale_modules(directory: Path, keep: str) -> list[Path]:
    """Built kernel modules in ``directory`` other than ``keep`` (older sources)."""
    return [p for p in directory.glob("_kernels_*") if not p.name.startswith(keep + ".")]


def build(out_dir: Path = compiled.PACKAGE, verbose: bool = False) -> Path:
    """Compile the entries into ``out_dir``; the module's path."""
    if compiled.KERNELS != "jit":
        raise RuntimeError(f"the build needs numba's JIT (SYNTHAIR_KERNELS=jit); "
                           f"this process runs {compiled.DESCRIPTION}")
    from numba.core import sigutils

    with warnings.catch_warnings():  # pycc is pending deprecation in numba; it works
        warnings.simplefilter("ignore")
        from numba.pycc import CC

    name = compiled.aot_module_name()
    _import_kernel_modules()
    with tempfile.TemporaryDirectory(prefix="synthair-kernels-") as tmp:
        cc = CC(name)
        cc.output_dir = tmp
        cc.target_cpu = "host"  # this machine's instructions, as the JIT uses
        cc.verbose = verbose
        for (module, entry), (dispatcher, argtypes) in sorted(compiled.ENTRIES.items()):
            args, _ = sigutils.normalize_signature(f"({argtypes},)")
            dispatcher.compile(args)
            signature = dispatcher.overloads[tuple(args)].signature
            cc.export(compiled.export_name(module, entry), signature)(dispatcher.py_func)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cc.compile()
        (built,) = Path(tmp).glob(name + ".*")
        out_dir.mkdir(parents=True, exist_ok=True)
        target = out_dir / built.name
        shutil.copy2(built, target.with_name(target.name + ".part"))
        os.replace(target.with_name(target.name + ".part"), target)
    for old in stale_modules(out_dir, name):
        old.unlink(missing_ok=True)
    return target


def main() -> int:
    t0 = time.perf_counter()
    try:
        path = build(verbose="-v" in sys.argv[1:])
    except Exception as exc:  # no compiler, no Python headers, numba cannot run, ...
        print(f"synthair: the ahead-of-time kernels were not built: "
              f"{type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    print(f"built {path.name} ({len(compiled.ENTRIES)} entry kernels) "
          f"in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
