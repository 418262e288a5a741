"""The kernel shim: the one place that decides how the hot kernels run.

A kernel is plain Python on floats and numpy arrays, written once. It runs one of three
ways, chosen here at import (``KERNELS``):

- ``"aot"``: compiled ahead of time. ``synthair kernels --build`` (run by ``make``;
  ``kernels_build.py``) compiles the entry kernels, with everything they call, from
  this very source into one extension module beside the package,
  ``_kernels_<hash>_<cpu>.<ext>``, named by a hash of the kernel sources
  (``_sources_hash``) and of the CPU's features. When the module of the current sources
  is there it is imported: numba is not (its import and its JIT cost about 0.7 s of
  every start and 140 MB of RSS), and no memory is ever made executable, so it runs
  under systemd's ``MemoryDenyWriteExecute=yes``.
- ``"jit"``: numba compiles each kernel at its first call (``njit(cache=True,
  nogil=True)``, cached on disk), where numba can make code executable.
- ``"plain"``: the very same functions run as Python (no numba, no built module, or a
  sandbox that forbids executable memory), giving the same numbers, slower.

``SYNTHAIR_KERNELS`` (``auto``, the default, or ``jit`` or ``plain``) forces a choice.
``jit_together`` compiles a module's kernels as one unit from their plain source, so no
kernel is ever written twice (tests/acceptance/test_compiled_paths.py runs one log both
ways).

The JIT cache lives in a directory named by the same hash (``_cache_dir``): numba
checks a cached function against its own file's content only, and a kernel that calls
a helper from another module (the filter step calls ``ekf_kernels.py``,
``butterworth.py``, ``force_model.py``) would otherwise load its old compiled copy of a
helper that has since changed. An edit elsewhere (the CLI, the daemon, a test)
recompiles nothing.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import re
import shutil
import sys
import types
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def _probe_nb(x):  # pragma: no cover - compiled
    return x + 1.0


def _can_make_executable() -> bool:
    """False if this process may not turn writable memory executable (systemd
    MemoryDenyWriteExecute=yes: a seccomp filter or the kernel's PR_SET_MDWE), as every
    JIT must: one anonymous page mapped read-write, then mprotect'ed read-execute.
    True when allowed or when this cannot be checked here (not POSIX)."""
    try:
        import ctypes
        import mmap

        mprotect = ctypes.CDLL(None, use_errno=True).mprotect
        page = mmap.mmap(-1, mmap.PAGESIZE, prot=mmap.PROT_READ | mmap.PROT_WRITE)
    except (ImportError, OSError, AttributeError, TypeError):
        return True
    mprotect.argtypes = (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int)
    mprotect.restype = ctypes.c_int
    try:
        buf = ctypes.c_char.from_buffer(page)
        ok = mprotect(ctypes.addressof(buf), mmap.PAGESIZE,
                      mmap.PROT_READ | mmap.PROT_EXEC) == 0
        del buf
    finally:
        page.close()
    return ok


def _module_file(dotted: str) -> Path | None:
    """The source file of a ``synthair_companion`` module, if it is one."""
    parts = dotted.split(".")[1:]
    base = PACKAGE.joinpath(*parts)
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


_IMPORT = re.compile(r"^\s*from (synthair_companion[\w.]*) import ([\w, ]*)|"
                     r"^\s*import (synthair_companion[\w.]*)", re.M)


def _kernel_sources() -> list[Path]:
    """The sources compiled code can come from: every module that compiles functions
    (``njit(``, ``compiled_helper(`` or ``jit_together(`` in it) and the package
    modules those import, recursively (glr.glr_evaluate is compiled into the pitot
    kernel). A text scan of
    about 10 ms; tests/unit/test_compiled_cache.py holds it to the import graph."""
    todo = []
    for p in PACKAGE.rglob("*.py"):
        data = p.read_bytes()
        if p.name != "compiled.py" and (b"njit(" in data or b"compiled_helper(" in data
                                        or b"jit_together(" in data):
            todo.append(p)
    seen: set[Path] = {Path(__file__).resolve()}
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        for m in _IMPORT.finditer(path.read_text(errors="ignore")):
            module = m.group(1) or m.group(3)
            names = [n.split(" as ")[0].strip() for n in (m.group(2) or "").split(",")]
            for dotted in [module] + [f"{module}.{n}" for n in names if n]:
                found = _module_file(dotted)
                if found is not None and found not in seen:
                    todo.append(found)
    return sorted(seen)


def _sources_hash() -> str:
    """A hash of the sources compiled code can come from (``_kernel_sources``)."""
    h = hashlib.sha256()
    for path in _kernel_sources():
        h.update(str(path.relative_to(PACKAGE)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _cache_dir() -> None:
    """Point numba's cache (NUMBA_CACHE_DIR, a documented setting) at a directory of
    this very source tree: ``<NUMBA_CACHE_DIR or the package's __pycache__>/numba-<hash>``.
    Directories of other hashes beside it are removed (every edit makes one). Where
    nothing can be written numba runs uncached."""
    base = Path(os.environ.get("NUMBA_CACHE_DIR") or PACKAGE / "__pycache__")
    if base.name.startswith("numba-"):  # already ours (a child process inherits it)
        return
    target = base / f"numba-{_sources_hash()}"
    try:
        target.mkdir(parents=True, exist_ok=True)
        for old in base.glob("numba-*"):
            if old != target and old.is_dir():
                shutil.rmtree(old, ignore_errors=True)
    except OSError:
        return
    os.environ["NUMBA_CACHE_DIR"] = str(target)
    config = getattr(sys.modules.get("numba"), "config", None)
    if config is not None:  # imported before us: its config has read the environment
        config.CACHE_DIR = str(target)


def _usable_njit():
    """numba's njit if it can compile and run code here, else None: the plain kernels
    give the same numbers, only slower. Where code cannot be made executable (systemd
    MemoryDenyWriteExecute=yes) numba is not even imported: it would fail anyway and
    leave LLVM, llvmlite and scipy.linalg loaded (about 117 MB of RSS). Otherwise
    importing it is not enough either, so a tiny kernel is compiled and run here, and
    any failure selects the plain kernels."""
    if not _can_make_executable():
        return None
    _cache_dir()
    # numba's CPU target, when it first loads, asks scipy for BLAS (numba.np.arraymath
    # imports scipy.linalg: a third of a short `process` run's start, docs/performance.md).
    # No kernel calls BLAS (np.dot, @, np.linalg; tests/unit/test_compiled_cache.py), so
    # the target starts without it; scipy.linalg imports normally afterwards.
    blocked = "scipy.linalg" not in sys.modules
    if blocked:
        sys.modules["scipy.linalg"] = None  # type: ignore[assignment]
    try:
        from numba import njit

        # cached like the kernels (compiling it afresh cost 0.3-0.6 s at every start);
        # loading cached machine code needs executable memory too, so it still probes
        if njit(cache=True)(_probe_nb)(1.0) != 2.0:
            return None
        return njit
    except Exception:  # ImportError, OSError/PermissionError from the JIT, numba errors
        return None
    finally:
        if blocked:
            sys.modules.pop("scipy.linalg", None)


#: the environment variable that forces a choice: auto (default), jit or plain
KERNELS_ENV = "SYNTHAIR_KERNELS"


def _cpu_tag() -> str:
    """A short hash of this CPU's instruction-set features (Linux: the ``flags`` or
    ``Features`` line of /proc/cpuinfo; elsewhere the machine type). The module is
    compiled for the CPU it was built on, and one carried to another CPU could execute
    instructions that CPU lacks; named by the features, it is simply not found there."""
    import platform

    tag = platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith(("flags", "Features")):
                    tag += line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return hashlib.sha256(tag.encode()).hexdigest()[:8]


def aot_module_name(sources_hash: str | None = None) -> str:
    """The ahead-of-time module's name for these sources and this CPU
    (``_kernels_<sources hash>_<cpu tag>``)."""
    return f"_kernels_{sources_hash or _sources_hash()}_{_cpu_tag()}"


def export_name(module: str, name: str) -> str:
    """The name entry ``module.name`` has in the ahead-of-time module
    (``core.ekf_step.step`` -> ``core_ekf_step__step``)."""
    return module.removeprefix("synthair_companion.").replace(".", "_") + "__" + name


def _load_aot():
    """The ahead-of-time module built from these very sources, or None."""
    try:
        return importlib.import_module(f"synthair_companion.{aot_module_name()}")
    except ImportError:  # not built, built for other sources, or not loadable here
        return None


def _choose() -> tuple[str, object, object]:
    """(KERNELS, the ahead-of-time module, numba's njit) for this process."""
    want = os.environ.get(KERNELS_ENV, "auto").strip().lower() or "auto"
    if want not in ("auto", "jit", "plain"):
        print(f"synthair: {KERNELS_ENV}={want!r} is not one of auto, jit, plain; using auto",
              file=sys.stderr)
        want = "auto"
    if want == "auto":
        aot = _load_aot()
        if aot is not None:
            return "aot", aot, None
    if want in ("auto", "jit"):
        jit = _usable_njit()
        if jit is not None:
            return "jit", None, jit
    return "plain", None, None


KERNELS, _AOT, njit = _choose()
#: True where the kernels run compiled (ahead of time or by numba's JIT)
HAVE_COMPILED = KERNELS != "plain"
#: what each choice is, for logs and ``synthair kernels``
DESCRIPTION = {"aot": "compiled ahead of time", "jit": "compiled by numba at first use",
               "plain": "plain Python (uncompiled)"}[KERNELS]

#: the entries Python code calls, for the ahead-of-time build (kernels_build.py), in the
#: "jit" choice: (module, name) -> (compiled function, its argument types in numba's
#: signature syntax)
ENTRIES: dict[tuple[str, str], tuple[object, str]] = {}


def entry(module: str, name: str, compiled=None, argtypes: str = ""):
    """The compiled entry ``module.name`` as Python calls it: the ahead-of-time one, or
    ``compiled`` (numba's, recorded for the build with its ``argtypes``); None
    uncompiled."""
    if _AOT is not None:
        return getattr(_AOT, export_name(module, name))
    if compiled is not None:
        ENTRIES[(module, name)] = (compiled, argtypes)
    return compiled


#: compiled functions the live path calls from compiled kernels only (compiled into
#: their callers; the daemon's warm-up, service/warmup.py, need not reach them)
HELPERS: set = set()
#: each plain function compiled so far -> its compiled copy
_COMPILED: dict = {}


def compiled_of(fn):
    """The compiled copy of the plain function ``fn`` (None if it has none)."""
    return _COMPILED.get(fn)


def compiled_helper(fn, **callees):
    """``fn`` compiled as a helper of other kernels (None without numba). ``callees``:
    names ``fn`` calls, bound to their compiled versions for the compiled copy only, so
    that the uncompiled ``fn`` keeps calling the plain Python functions (numba resolves
    a global when it compiles; Python when it calls)."""
    if njit is None:
        return None
    plain = fn
    if callees:
        fn = types.FunctionType(fn.__code__, {**fn.__globals__, **callees}, fn.__name__,
                                fn.__defaults__, fn.__closure__)
    d = njit(cache=True, nogil=True)(fn)
    HELPERS.add(d)
    _COMPILED[plain] = d
    return d


def jit_together(ns: dict, names: tuple[str, ...], entries: dict[str, str] | None = None
                 ) -> dict:
    """Compile the plain functions ``ns[name]`` (a module's ``globals()``) as one unit,
    the one-source rule made mechanical: each compiled copy resolves its globals in a
    copy of ``ns`` where these names, and every plain function compiled before (by
    this or :func:`compiled_helper`, in any module), are their compiled copies. The
    plain functions in ``ns`` are untouched: without numba they are what runs, calling
    each other. Returns name -> compiled function ({} uncompiled). ``entries``: the
    names Python calls, each with its argument types (numba's signature syntax, for the
    ahead-of-time build); the others count as :data:`HELPERS`. With the ahead-of-time
    module only the entries are returned, from it."""
    entries = entries or {}
    if _AOT is not None:
        return {name: entry(ns["__name__"], name) for name in entries}
    if njit is None:
        return {}
    scope = dict(ns)
    for key, value in ns.items():
        if isinstance(value, types.FunctionType) and value in _COMPILED:
            scope[key] = _COMPILED[value]
    out = {}
    for name in names:
        fn = ns[name]
        copy = types.FunctionType(fn.__code__, scope, fn.__name__, fn.__defaults__,
                                  fn.__closure__)
        d = njit(cache=True, nogil=True)(copy)
        scope[name] = d
        out[name] = d
        _COMPILED[fn] = d
        if name in entries:
            entry(ns["__name__"], name, d, entries[name])
        else:
            HELPERS.add(d)
    return out
