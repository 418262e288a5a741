"""The compiled kernels' cache follows the package's sources (compiled._cache_dir)."""

from __future__ import annotations

import sys

from synthair_companion import compiled


def test_the_cache_directory_is_named_by_the_sources_and_replaces_older_ones(
        tmp_path, monkeypatch):
    numba = sys.modules.get("numba")
    if numba is not None:
        monkeypatch.setattr(numba.config, "CACHE_DIR", numba.config.CACHE_DIR)
    stale = tmp_path / "numba-0123456789abcdef"
    (stale / "x").mkdir(parents=True)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    compiled._cache_dir()
    target = tmp_path / f"numba-{compiled._sources_hash()}"
    assert compiled.os.environ["NUMBA_CACHE_DIR"] == str(target)
    assert target.is_dir() and not stale.exists()
    if numba is not None:
        assert numba.config.CACHE_DIR == str(target)
    # a child process inherits the directory and keeps it
    compiled._cache_dir()
    assert compiled.os.environ["NUMBA_CACHE_DIR"] == str(target)


def test_the_hash_follows_the_compiled_sources_only(tmp_path, monkeypatch):
    pkg = tmp_path / "synthair_companion"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "compiled.py").write_text("")
    (pkg / "kernel.py").write_text("from synthair_companion.sub import helper\n"
                                   "k = njit(lambda x: helper.f(x))\n")
    (pkg / "sub" / "helper.py").write_text("def f(x):\n    return 1\n")
    (pkg / "cli.py").write_text("print('hello')\n")
    monkeypatch.setattr(compiled, "PACKAGE", pkg)
    monkeypatch.setattr(compiled, "__file__", str(pkg / "compiled.py"))
    h0 = compiled._sources_hash()
    assert compiled._sources_hash() == h0
    (pkg / "cli.py").write_text("print('hello again')\n")  # no compiled code
    assert compiled._sources_hash() == h0
    (pkg / "sub" / "helper.py").write_text("def f(x):\n    return 2\n")  # a callee
    assert compiled._sources_hash() != h0


def test_the_hashed_sources_are_the_compiled_modules_and_their_imports():
    """The text scan (compiled._kernel_sources) against the import graph parsed with
    ast: the modules that call njit, compiled_helper or jit_together, and every package module they
    import, recursively."""
    import ast

    pkg = compiled.PACKAGE
    seeds = set()
    for path in pkg.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_bytes())):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id in ("njit", "compiled_helper", "jit_together")):
                seeds.add(path)
    closure, todo = set(), list(seeds)
    while todo:
        path = todo.pop()
        if path in closure:
            continue
        closure.add(path)
        for node in ast.walk(ast.parse(path.read_bytes())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                if name.split(".")[0] == "synthair_companion":
                    found = compiled._module_file(name)
                    if found is not None:
                        todo.append(found)
    assert set(compiled._kernel_sources()) == closure | {pkg / "compiled.py"}
    assert pkg / "monitors" / "glr.py" in closure  # compiled into the pitot kernel


def test_no_compiled_source_calls_blas():
    """numba's target is started without scipy's BLAS (compiled._usable_njit): no source
    compiled code can come from may use what needs it (np.dot, @, np.linalg, ...)."""
    import re

    blas = re.compile(r"np\.(dot|vdot|inner|outer|matmul|linalg|kron|tensordot|einsum)\b"
                      r"|[\w)\]] @ [\w(]")
    hits = [f"{p.name}:{n}" for p in compiled._kernel_sources()
            for n, line in enumerate(p.read_text().splitlines(), 1)
            if blas.search(line.split("#")[0])]
    assert not hits, hits


def test_numba_starts_without_scipy_linalg_which_still_imports_after():
    import subprocess

    code = ("import sys; import synthair_companion.compiled as c\n"
            "print(c.HAVE_COMPILED, 'scipy.linalg' in sys.modules)\n"
            "import scipy.linalg; print(scipy.linalg.solve([[2.0]], [4.0])[0])\n")
    env = {**compiled.os.environ, compiled.KERNELS_ENV: "jit"}  # numba's target, started
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120, env=env).stdout.split()
    assert out[1:] == ["False", "2.0"], out
