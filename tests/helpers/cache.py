"""An empty kernel cache for one test, sharing this machine's compiled marchers."""

from __future__ import annotations

from pathlib import Path


def fresh_cache(folder: Path) -> Path:
    """`folder` as an FSURF_CACHE_DIR with no kernels, plans or meanings, whose numba/ is this machine's.

    A test of the kernel cache needs its kernels cold, not every marcher:
    compiled from nothing they take minutes, and the run's warm-up has
    compiled them once already (tests/conftest.py).
    """
    from fsurf import jitcache

    shared = jitcache.cache_dir() / "numba"  # the cache folder of this process, before a test moves it
    shared.mkdir(parents=True, exist_ok=True)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "numba").symlink_to(shared, target_is_directory=True)
    return folder
