"""Keep numba's on-disk cache in step with the package's compiled sources.

numba checks a cached function against its own file only. A cached function that calls a
compiled function of another file keeps the callee's machine code from when it was
compiled: after an edit to :mod:`meso_gym.physics.fixed_step`, the cached
:func:`meso_gym.physics.batch.push_batch` went on running the old ``push_kernel``, so timings
and bit-for-bit checks ran the old kernel. :func:`refresh` hashes the sources of every
module of the package that compiles with numba and, when the hash is not the one stored
beside the cache, removes the package's cache files so that everything compiles afresh.
``import meso_gym`` calls it before any compiled module loads.

The cache is where numba keeps it: next to the sources (``__pycache__``), or, with
``NUMBA_CACHE_DIR`` set or a source directory that cannot be written (a read-only
install), where numba's own cache locators put it (only then is numba imported here).
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

STAMP_NAME = "numba-sources.sha256"
"""The file, in the cache directory of the package's top level, that holds the hash of
the compiled sources."""
CACHE_SUFFIXES = (".nbi", ".nbc")
"""numba's index and data files."""


_IMPORTS_NUMBA = re.compile(r"^\s*(import numba|from numba[ .])", re.MULTILINE)
"""A line that imports numba (a file that only names it in its text is no compiled source)."""


def compiled_sources(package_dir: Path) -> list[Path]:
    """The package's Python files that import numba, sorted."""
    return sorted(p for p in package_dir.rglob("*.py")
                  if "__pycache__" not in p.parts
                  and _IMPORTS_NUMBA.search(p.read_text(encoding="utf-8")))


def sources_hash(package_dir: Path, sources: list[Path] | None = None) -> str:
    """SHA-256 over the relative path and the bytes of each :func:`compiled_sources` file
    (``sources``, when the caller has them already)."""
    digest = hashlib.sha256()
    for path in compiled_sources(package_dir) if sources is None else sources:
        digest.update(path.relative_to(package_dir).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()


def cache_dir(source: Path) -> Path | None:
    """The directory numba caches the functions of ``source`` in: its ``__pycache__``
    when no ``NUMBA_CACHE_DIR`` is set and that can be written, else the one numba's
    locators pick (``NUMBA_CACHE_DIR``, then the user-wide cache); None if none can be
    written."""
    in_tree = source.parent / "__pycache__"
    if not os.environ.get("NUMBA_CACHE_DIR"):
        try:
            in_tree.mkdir(exist_ok=True)
            if os.access(in_tree, os.W_OK):
                return in_tree
        except OSError:
            pass
    from numba.core import caching

    for locator in (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator,
                    caching.UserWideCacheLocator):
        found = locator.from_function(compiled_sources, str(source))  # any function: a line number
        if found is not None:
            return Path(found.get_cache_path())
    return None


def refresh(package_dir: Path | None = None) -> list[Path]:
    """Remove the package's numba cache files when its compiled sources changed since
    they were written; returns the files removed (none when the sources are unchanged or
    the cache cannot be written)."""
    package_dir = Path(package_dir or Path(__file__).parent)
    try:
        sources = compiled_sources(package_dir)
        if not sources:
            return []
        top = cache_dir(package_dir / "__init__.py")
        if top is None:
            return []
        stamp = top / STAMP_NAME
        current = sources_hash(package_dir, sources)
        if stamp.is_file() and stamp.read_text(encoding="utf-8").strip() == current:
            return []
        removed = []
        for directory in sorted({d for d in map(cache_dir, sources) if d is not None}):
            for path in directory.iterdir():
                if path.suffix in CACHE_SUFFIXES:
                    path.unlink(missing_ok=True)
                    removed.append(path)
        top.mkdir(parents=True, exist_ok=True)
        tmp = stamp.with_name(f"{STAMP_NAME}.{os.getpid()}")
        tmp.write_text(current + "\n", encoding="utf-8")
        tmp.replace(stamp)
        return removed
    except OSError:  # nowhere to keep a cache: numba compiles afresh anyway
        return []
