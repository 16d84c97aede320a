"""fsurf.jitcache: entry points tell a cold cache from a warm one, and a first compile says so once."""

import ast
import os
from pathlib import Path

import numpy as np
import pytest
from numba import prange, types

from fsurf import jitcache


def _double(x, out):
    for i in prange(x.shape[0]):
        out[i] = 2.0 * x[i]


def _signature():
    return types.void(types.float64[::1], types.float64[::1])


# made when this module is imported, so that a child process compiling it aside finds it (jitcache.ENTRIES)
ASIDE = jitcache.Entry("test doubler aside", _double, _signature, estimate_s=3.0)


class Fake:
    def __init__(self, name, cached, seconds):
        self.name, self._cached, self.seconds, self.loaded = name, cached, seconds, False

    def cached(self):
        return self._cached

    def expected_s(self):
        return self.seconds

    def load(self):
        self.loaded = True

    def compiling_aside(self):
        return False


def test_a_first_compile_is_announced_once(monkeypatch):
    said = []
    monkeypatch.setattr(jitcache, "announce", said.append)
    entries = [Fake("robust marcher", False, 4.0), Fake("shader", False, 1.5), Fake("sampler", True, 9.0)]
    jitcache.prepare(entries)
    line = "compiling fsurf's robust marcher, shader for this machine, once (≈6 s; 'fsurf warmup' does it ahead)"
    assert said == [line]
    assert all(e.loaded for e in entries)
    said.clear()
    jitcache.prepare([Fake("sampler", True, 9.0), Fake("tiny", False, 0.4)])  # warm, or under a second: quiet
    assert said == []


def test_an_entry_knows_whether_the_cache_holds_it(tmp_path, monkeypatch):
    monkeypatch.setenv("FSURF_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(jitcache, "ENTRIES", dict(jitcache.ENTRIES))  # fsurf's own list stays fsurf's (warmup)
    entry = jitcache.Entry("test doubler", _double, _signature, estimate_s=3.0)
    assert not entry.cached() and entry.expected_s() == 3.0
    x, out = np.arange(5.0), np.empty(5)
    entry.load()(x, out)
    assert (out == 2 * x).all() and entry.cached()
    again = jitcache.Entry("test doubler", _double, _signature)  # as a new process sees it: numba's index
    assert again.cached()
    again.load()(x, out)
    assert again.dispatcher.stats.cache_hits and (out == 2 * x).all()
    assert 0 < again.expected_s() < 600  # this machine's own compile time, recorded for the next estimate
    assert any((tmp_path / "numba").rglob("*.nbi"))  # in fsurf's cache folder, not beside the sources


def _aside_entry(tmp_path, monkeypatch):
    """ASIDE as a new process sees it, with an empty cache folder, and a path a child process finds this module on."""
    monkeypatch.setenv("FSURF_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.setattr(jitcache, "ENTRIES", dict(jitcache.ENTRIES))
    return jitcache.Entry(ASIDE.name, _double, _signature, estimate_s=3.0)


def test_an_entry_compiled_aside_loads_what_the_child_cached(tmp_path, monkeypatch):
    """A machine's first render compiles its marcher in a child process (Entry.compile_aside) while it compiles the
    kernels itself: it says so once, and `load` waits for the child and loads its machine code from the cache."""
    said = []
    monkeypatch.setattr(jitcache, "announce", said.append)
    entry = _aside_entry(tmp_path, monkeypatch)
    assert not entry.cached()
    assert entry.compile_aside() and entry.compiling_aside()
    assert not entry.compile_aside()  # one child at a time
    assert len(said) == 1 and "test doubler aside" in said[0] and "beside the equation's kernels" in said[0]
    jitcache.prepare([entry])  # (it does not say so again)
    assert len(said) == 1 and not entry.compiling_aside()
    x, out = np.arange(5.0), np.empty(5)
    entry.load()(x, out)
    assert (out == 2 * x).all()
    assert sum(entry.dispatcher.stats.cache_hits.values()) == 1  # the child's machine code, not compiled here
    assert not entry.compile_aside()  # loaded: nothing to do


def test_ctrl_c_while_waiting_for_a_compile_aside_stops_the_child(tmp_path, monkeypatch):
    entry = _aside_entry(tmp_path, monkeypatch)
    monkeypatch.setattr(jitcache, "announce", None)
    assert entry.compile_aside()
    child = entry._aside
    wait = child.wait

    def interrupted(*args, **kwargs):  # Ctrl-C lands while the child compiles
        child.wait = wait
        raise KeyboardInterrupt

    child.wait = interrupted
    with pytest.raises(KeyboardInterrupt):
        entry.load()
    assert child.poll() is not None and child not in jitcache._ASIDE_CHILDREN  # stopped, not left compiling
    assert not entry.compiling_aside() and not entry.cached()


def test_every_module_with_compiled_code_is_in_the_cache_key():
    """A module that compiles (njit, cached_jit, an Entry) is hashed into numba's cache folder's name.

    numba checks only a cached function's own file, so a change to a callee in
    another module would otherwise load stale machine code.
    """
    package = Path(jitcache.__file__).parent
    compiling = set()
    for path in package.rglob("*.py"):
        imported = {
            (node.module, alias.name)
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
            if isinstance(node, ast.ImportFrom)
            for alias in node.names
        }
        compilers = {("numba", "njit"), ("fsurf.jitcache", "cached_jit"), ("fsurf.jitcache", "Entry")}
        if imported & compilers and path.name != "jitcache.py":  # it defines them, compiles nothing
            compiling.add(path.relative_to(package).as_posix())
    assert compiling - set(jitcache.COMPILED_MODULES) == set()
    assert all((package / name).exists() for name in jitcache.COMPILED_MODULES)


def _calls_in(dispatcher, name: str) -> int:
    """How many calls of the runtime function `name` the compiled code of `dispatcher` makes (every signature)."""
    return sum(r.library.get_llvm_str().count(f"call void @{name}(") for r in dispatcher.overloads.values())


def test_a_borrowing_helper_counts_no_references_where_njit_does():
    """The point of `borrowing`: a helper handed arrays in a loop makes no atomic reference counts, and
    gives the same answer as the same helper under plain njit (which counts them)."""
    from numba import njit

    def segment_sum(a, lo, hi):
        s = 0.0
        for i in range(lo, hi):
            s += a[i]
        return s

    def caller(helper):
        def run(a, b):
            total = 0.0
            for k in range(a.size - 1):
                total += helper(a, k, k + 2) * b[k] + helper(b[k:], 0, 1)
            return total

        return njit(run)

    plain, borrowed = njit(segment_sum), jitcache.borrowing(segment_sum)
    a, b = np.linspace(0.0, 1.0, 50), np.linspace(1.0, 2.0, 50)
    with_counts, without = caller(plain), caller(borrowed)
    assert without(a, b) == with_counts(a, b)
    assert _calls_in(plain, "NRT_incref") + _calls_in(plain, "NRT_decref") > 0
    assert _calls_in(borrowed, "NRT_incref") + _calls_in(borrowed, "NRT_decref") == 0


def test_a_borrowing_helper_cannot_allocate():
    """An allocation needs numba's runtime, which a borrowing helper leaves out: numba refuses to compile it,
    so a helper that starts to allocate cannot hand the caller an array nobody counts."""
    from numba.core.errors import TypingError

    @jitcache.borrowing
    def makes(n):
        return np.empty(n)

    with pytest.raises(TypingError):
        makes(3)


LOADED = """
import sys
from fsurf.ui.cli import main
assert main(["render", "sin(x) sin(y) sin(z) = -0.1", "--size", "64x64", "-o", sys.argv[1]]) == 0
print("numba.np.arrayobj" in sys.modules)
"""


def test_a_cached_render_leaves_numbas_implementation_modules_unimported(tmp_path):
    """Loading the certified marcher from the cache needs none of numba's implementation modules (their
    environments' globals serve only object mode): numba.np.arrayobj stays unimported, 30-60 ms a cached
    render saves, and the image is the one numba's own loader gives (FSURF_FULL_LOADS=1)."""
    import subprocess
    import sys

    from fsurf import image

    def render(name, **env):
        run = [sys.executable, "-c", LOADED, str(tmp_path / name)]
        done = subprocess.run(run, check=True, capture_output=True, text=True, env={**os.environ, **env})
        return done.stdout.split("\n")[-2]

    render("warm.png")  # compiles, where this machine has not yet
    assert render("quick.png") == "False"
    assert render("full.png", FSURF_FULL_LOADS="1") == "True"
    quick, full = image.read(tmp_path / "quick.png"), image.read(tmp_path / "full.png")
    np.testing.assert_array_equal(quick.pixels, full.pixels)
