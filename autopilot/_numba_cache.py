"""Where numba caches the compiled kernels: one directory per version of the sources.

numba invalidates a cached kernel only when the file that defines it changes, not when a
kernel it calls from another file does; editing ``controllers/kernel.py`` would leave the
autopilot's fused step running the old controller. Keying the cache directory on a hash of the
sources that define kernels makes any edit recompile everything (about 20 s, once). An explicit
NUMBA_CACHE_DIR is left alone.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

_PACKAGES = ("autopilot", "sitl")  # the packages that define kernels


def _sources_digest() -> str:
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for package in _PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            source = path.read_bytes()
            if b"@njit" in source:  # only kernels matter; other edits keep the cache
                digest.update(path.relative_to(root).as_posix().encode())
                digest.update(source)
    return digest.hexdigest()[:16]


def configure() -> None:
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    os.environ["NUMBA_CACHE_DIR"] = str(base / "morphquad" / f"numba-{_sources_digest()}")
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba was imported first: it has read its environment already
        config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]
