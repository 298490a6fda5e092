"""The numba cache guard: stale cache files go when a compiled source changes."""

from __future__ import annotations

from pathlib import Path

import pytest

from meso_gym import _jit_cache


def _package(tmp_path: Path) -> Path:
    pkg = tmp_path / "pkg"
    (pkg / "sub" / "__pycache__").mkdir(parents=True)
    (pkg / "__pycache__").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "kernel.py").write_text("import numba\n")
    (pkg / "sub" / "batch.py").write_text("import numba  # calls kernel\n")
    (pkg / "plain.py").write_text("x = 1\n")
    (pkg / "docs.py").write_text('"""Runs on numba\'s threads (imports none)."""\n')
    for name in ("kernel.f-1.py311.nbi", "kernel.f-1.py311.1.nbc"):
        (pkg / "__pycache__" / name).write_text("cached")
    (pkg / "sub" / "__pycache__" / "batch.g-3.py311.nbi").write_text("cached")
    (pkg / "__pycache__" / "plain.cpython-311.pyc").write_text("bytecode")
    return pkg


@pytest.fixture(autouse=True)
def _no_cache_dir(monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)


def test_compiled_sources_are_the_numba_modules(tmp_path):
    pkg = _package(tmp_path)
    assert [p.relative_to(pkg).as_posix() for p in _jit_cache.compiled_sources(pkg)] == [
        "kernel.py", "sub/batch.py"]


def test_an_edit_to_one_compiled_source_clears_every_cache_file(tmp_path):
    pkg = _package(tmp_path)
    removed = _jit_cache.refresh(pkg)  # no stamp yet: the cache cannot be trusted
    assert sorted(p.name for p in removed) == ["batch.g-3.py311.nbi", "kernel.f-1.py311.1.nbc",
                                               "kernel.f-1.py311.nbi"]
    assert (pkg / "__pycache__" / "plain.cpython-311.pyc").exists()  # bytecode is not numba's
    assert (pkg / "__pycache__" / _jit_cache.STAMP_NAME).read_text().strip() == _jit_cache.sources_hash(pkg)

    (pkg / "__pycache__" / "kernel.f-1.py311.nbi").write_text("cached again")
    assert _jit_cache.refresh(pkg) == []  # unchanged sources keep the cache
    assert (pkg / "__pycache__" / "kernel.f-1.py311.nbi").exists()

    (pkg / "kernel.py").write_text("import numba\n# edited\n")  # the callee, not its caller
    assert [p.name for p in _jit_cache.refresh(pkg)] == ["kernel.f-1.py311.nbi"]


def test_an_edit_outside_the_compiled_sources_keeps_the_cache(tmp_path):
    pkg = _package(tmp_path)
    _jit_cache.refresh(pkg)
    (pkg / "__pycache__" / "kernel.f-1.py311.nbi").write_text("cached")
    (pkg / "plain.py").write_text("x = 2\n")
    assert _jit_cache.refresh(pkg) == []
    (pkg / "docs.py").write_text('"""Names numba, edited."""\n')  # names numba, imports none
    assert _jit_cache.refresh(pkg) == []


def test_a_cache_kept_elsewhere_is_cleared_there(tmp_path, monkeypatch):
    """With ``NUMBA_CACHE_DIR`` numba keeps the cache under it (a directory per source
    directory): the stale files go there, and the in-tree ones are not numba's then."""
    from numba.core import caching, config

    pkg = _package(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(elsewhere))
    monkeypatch.setattr(config, "CACHE_DIR", str(elsewhere))
    kernel_dir = Path(caching.UserProvidedCacheLocator.from_function(
        _package, str(pkg / "kernel.py")).get_cache_path())
    batch_dir = Path(caching.UserProvidedCacheLocator.from_function(
        _package, str(pkg / "sub" / "batch.py")).get_cache_path())
    assert elsewhere in kernel_dir.parents and kernel_dir != batch_dir
    assert _jit_cache.cache_dir(pkg / "kernel.py") == kernel_dir
    (kernel_dir / "kernel.f-1.py311.nbi").write_text("cached")
    (batch_dir / "batch.g-3.py311.nbi").write_text("cached")
    removed = _jit_cache.refresh(pkg)
    assert sorted(removed) == sorted([kernel_dir / "kernel.f-1.py311.nbi",
                                      batch_dir / "batch.g-3.py311.nbi"])
    assert (kernel_dir / _jit_cache.STAMP_NAME).is_file()
    assert (pkg / "__pycache__" / "kernel.f-1.py311.nbi").exists()
    assert _jit_cache.refresh(pkg) == []


def test_the_installed_package_is_stamped_with_its_sources():
    pkg = Path(_jit_cache.__file__).parent
    stamp = _jit_cache.cache_dir(pkg / "__init__.py") / _jit_cache.STAMP_NAME
    assert stamp.read_text().strip() == _jit_cache.sources_hash(pkg)  # import meso_gym refreshed it
