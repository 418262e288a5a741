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


def test_the_hash_changes_with_any_source(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    return 1\n")
    monkeypatch.setattr(compiled, "PACKAGE", pkg)
    h0 = compiled._sources_hash()
    assert compiled._sources_hash() == h0
    (pkg / "sub" / "b.py").write_text("def f():\n    return 2\n")
    assert compiled._sources_hash() != h0
