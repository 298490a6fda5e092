"""Keep numba's on-disk cache in step with the package's compiled sources.

numba checks a cached function against its own file's time stamp only. A cached function
that calls a compiled function of another file keeps the callee's machine code from
when it was compiled: after an edit to :mod:`meso_gym._kernel`, the cached
:func:`meso_gym._batch.push_batch` went on running the old ``push_kernel``, so timings
and bit-for-bit checks ran the old kernel. :func:`refresh` hashes the sources of every
module of the package that compiles with numba and, when the hash is not the one stored
beside the cache, removes the package's cache files so that everything compiles afresh.
``import meso_gym`` calls it before any compiled module loads.

Only the cache next to the sources (``__pycache__``) is handled: where numba keeps it
elsewhere (``NUMBA_CACHE_DIR``, or a read-only install) nothing is removed, and a
development checkout should not set ``NUMBA_CACHE_DIR``.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

STAMP_NAME = "numba-sources.sha256"
"""The file, in the package's top ``__pycache__``, that holds the hash of the compiled sources."""
CACHE_SUFFIXES = (".nbi", ".nbc")
"""numba's index and data files."""


def compiled_sources(package_dir: Path) -> list[Path]:
    """The package's Python files that use numba, sorted."""
    return sorted(p for p in package_dir.rglob("*.py")
                  if "__pycache__" not in p.parts and "numba" in p.read_text(encoding="utf-8"))


def sources_hash(package_dir: Path) -> str:
    """SHA-256 over the relative path and the bytes of each :func:`compiled_sources` file."""
    digest = hashlib.sha256()
    for path in compiled_sources(package_dir):
        digest.update(path.relative_to(package_dir).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()


def refresh(package_dir: Path | None = None) -> list[Path]:
    """Remove the package's numba cache files when its compiled sources changed since
    they were written; returns the files removed (none when the sources are unchanged,
    when ``NUMBA_CACHE_DIR`` moves the cache away, or when the cache cannot be written)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return []
    package_dir = Path(package_dir or Path(__file__).parent)
    stamp = package_dir / "__pycache__" / STAMP_NAME
    try:
        current = sources_hash(package_dir)
        if stamp.is_file() and stamp.read_text(encoding="utf-8").strip() == current:
            return []
        removed = []
        for cache_dir in package_dir.rglob("__pycache__"):
            for path in cache_dir.iterdir():
                if path.suffix in CACHE_SUFFIXES:
                    path.unlink(missing_ok=True)
                    removed.append(path)
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_name(f"{STAMP_NAME}.{os.getpid()}")
        tmp.write_text(current + "\n", encoding="utf-8")
        tmp.replace(stamp)
        return removed
    except OSError:  # a read-only install: numba then keeps its cache elsewhere
        return []
