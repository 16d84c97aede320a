"""Where fsurf's caches live, and numba's cache folder for fsurf's compiled modules, named by their sources.

numba checks only the file that defines a cached function against its cache,
but fsurf's compiled code calls across modules: the certified, polynomial and
skipping marchers inline fsurf/march/rays.py's helpers, the inclusion
functions call the fourier evaluator. An update that changes one of those files (a
`git pull` on an editable install) would leave the others' stale machine
code in place. So fsurf's compiled modules are cached in a folder named by
the hash of all their sources together: any change to any of them compiles
afresh, once, and nothing else is affected (generated kernels carry the
hashes of what they call in their own source, see fsurf/kernels/).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
from pathlib import Path

# the modules (paths under fsurf/) whose compiled functions call one another
COMPILED_MODULES = (
    "kernels/signatures.py",
    "kernels/inclusion.py",
    "fourier/evaluate.py",
    "march/rays.py",
    "march/robust.py",
    "march/skip.py",
    "march/certified.py",
    "march/roots.py",
    "app/sampling.py",
)


def cache_dir() -> Path:
    """Where kernels live: $FSURF_CACHE_DIR, else the user's cache directory."""
    explicit = os.environ.get("FSURF_CACHE_DIR")
    if explicit:
        return Path(explicit).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "fsurf"


def cache_file(kind: str, key: str, suffix: str) -> Path:
    """Where data made from `key` is cached: in the folder `kind`, named by its hash and the Python version."""
    name = hashlib.sha256(key.encode()).hexdigest()[:20]
    return cache_dir() / kind / f"{name}-py{sys.version_info[0]}{sys.version_info[1]}{suffix}"


def sources_digest() -> str:
    """One hash of the compiled modules' sources."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for name in COMPILED_MODULES:
        digest.update((here / name).read_bytes())
    return digest.hexdigest()[:16]


@contextlib.contextmanager
def compiled_modules():
    """While fsurf's compiled modules are imported, numba caches their functions under their sources' hash.

    The folder is $NUMBA_CACHE_DIR/fsurf-HASH when the user set one, else
    fsurf's cache folder's numba/HASH. numba's setting is restored after, so
    other code in the process keeps its own cache.
    """
    import numba

    base = os.environ.get("NUMBA_CACHE_DIR")
    folder = Path(base) / f"fsurf-{sources_digest()}" if base else cache_dir() / "numba" / sources_digest()
    previous = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(folder)
    try:
        yield folder
    finally:
        numba.config.CACHE_DIR = previous


def compile_parallel(signature, function):
    """`function` compiled for `signature`, parallel, cached under the compiled sources' hash (see above)."""
    from numba import njit

    with compiled_modules():
        return njit(signature, parallel=True, cache=True, nogil=True, error_model="numpy")(function)
