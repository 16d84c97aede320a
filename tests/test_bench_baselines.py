"""bench/baselines/bisection.py, the old certified marcher: numba caches it by its own source and fsurf's.

It is bench code, not among fsurf.jitcache.COMPILED_MODULES, so fsurf's
digest alone would load its stale machine code after an edit to it.
"""

from pathlib import Path

from bench.baselines import bisection
from fsurf import jitcache


def test_its_cache_folder_follows_its_source_and_fsurf_s(monkeypatch):
    here = bisection.cache_folder()
    assert here.name.startswith("bench-bisection-")
    assert bisection.cache_folder(Path(bisection.__file__).read_bytes()) == here
    assert bisection.cache_folder(Path(bisection.__file__).read_bytes() + b"\n# an edit\n") != here
    monkeypatch.setattr(jitcache, "sources_digest", lambda: "another fsurf")
    assert bisection.cache_folder() != here


def test_numba_caches_the_marcher_in_that_folder():
    cache_path = Path(bisection.ENTRY.dispatcher._cache._cache_path)  # numba's folder for it (nothing compiled)
    assert bisection.cache_folder() in (cache_path, *cache_path.parents)


def test_fsurf_warmup_leaves_it_out():
    """`fsurf warmup` (and a cluster's) compiles fsurf's entry points, not a benchmark's made in the same process."""
    from fsurf.app import warmup

    assert bisection.ENTRY.name in jitcache.ENTRIES
    names = {entry.name for entry in warmup.entries()}
    assert bisection.ENTRY.name not in names and "certified marcher" in names
