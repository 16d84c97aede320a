"""fsurf.jitcache: entry points tell a cold cache from a warm one, and a first compile says so once."""

import ast
from pathlib import Path

import numpy as np
from numba import prange, types

from fsurf import jitcache


def _double(x, out):
    for i in prange(x.shape[0]):
        out[i] = 2.0 * x[i]


def _signature():
    return types.void(types.float64[::1], types.float64[::1])


class Fake:
    def __init__(self, name, cached, seconds):
        self.name, self._cached, self.seconds, self.loaded = name, cached, seconds, False

    def cached(self):
        return self._cached

    def expected_s(self):
        return self.seconds

    def load(self):
        self.loaded = True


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
