"""`fsurf warmup --jobs N`: cold entry points compile in N processes at once, into the machine's cache."""

import subprocess
import sys

import pytest

from fsurf import jitcache
from fsurf.app import warmup


def test_the_split_gives_each_process_about_the_same_time():
    names = ["certified", "packet", "solver", "robust", "sweep", "skip", "band", "join", "shader"]
    seconds = [57.0, 27.0, 9.6, 9.2, 7.5, 6.2, 5.5, 4.6, 2.4]
    shares = warmup.split(names, seconds, 2)
    cost = dict(zip(names, seconds, strict=True))
    totals = sorted(sum(cost[n] for n in share) for share in shares)
    assert sorted(n for share in shares for n in share) == sorted(names)
    assert totals[1] - totals[0] <= max(seconds[1:]), totals  # not certified's 57 s against all the rest
    assert shares[0][0] == "certified"  # longest first
    assert warmup.split(["a"], [1.0], 3) == [["a"], [], []]


def test_entries_compiled_in_other_processes_land_in_this_machine_s_cache(tmp_path, monkeypatch):
    """Two cheap entries, compiled by two warm-up processes into an empty cache folder, are then cached here."""
    monkeypatch.setenv("FSURF_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    warmup.entries()
    names = ["cell tester", "sampler"]
    imported = {name: jitcache.ENTRIES[name] for name in names}
    # new Entry objects: the ones imported above have their cache folder fixed already (numba sets it once)
    fresh = {
        name: jitcache.Entry(name, jitcache.ENTRIES[name].function, jitcache.ENTRIES[name].signature) for name in names
    }
    try:
        assert not any(entry.cached() for entry in fresh.values())
        said = []
        warmed = warmup._in_processes([[name] for name in names], 2, said.append, "entries")
        assert sorted(w.name for w in warmed) == names and all(w.compiled for w in warmed) and said == warmed
        assert all(entry.cached() for entry in fresh.values())
    finally:
        jitcache.ENTRIES.update(imported)  # Entry() registered the fresh ones under fsurf's names


def test_a_failing_warm_up_process_is_an_error_that_says_why():
    with pytest.raises(
        RuntimeError,
        match=r"a warm-up process failed: .*FsurfError: .*line 1, column 5: missing operand .*\n  x \+ = 1\n      \^",
    ):
        warmup._in_processes([["x + = 1"]], 1, None, "scenes")


def test_jobs_must_be_positive():
    r = subprocess.run([sys.executable, "-m", "fsurf", "warmup", "--jobs", "0"], capture_output=True, text=True)
    assert r.returncode == 2 and "--jobs must be 1 or more" in r.stderr and "Traceback" not in r.stderr
