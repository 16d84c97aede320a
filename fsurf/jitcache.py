"""Where fsurf's caches live, and numba's cache folder for fsurf's compiled modules, named by their sources.

numba checks only the file that defines a cached function against its cache,
but fsurf's compiled code calls across modules: the certified (frustum, proven), polynomial and
skipping marchers inline fsurf/march/rays.py's helpers, the inclusion
functions call the fourier evaluator. An update that changes one of those files (a
`git pull` on an editable install) would leave the others' stale machine
code in place. So fsurf's compiled modules are cached in a folder named by
the hash of all their sources together: any change to any of them compiles
afresh, once, and nothing else is affected (generated kernels carry the
hashes of what they call in their own source, see fsurf/kernels/).

Each of fsurf's parallel entry points (a marcher, the empty-space pre-pass,
the sampler) is an `Entry`: compiled on first use, or loaded from that
cache. A cold cache is told apart from a warm one by numba's own index, so
the first compile on a machine says so in one line (`announce`, stderr by
default) before the seconds it takes; `fsurf warmup` compiles every entry
ahead of time. Loads from the cache skip numba's registry refresh
(`quick_loads`): it imports and installs every typing and lowering registry
numba has, which only compiling needs (numba's compiler refreshes them
itself), and it was a third of a cached render's start-up.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import hashlib
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

# the modules (paths under fsurf/) whose compiled functions call one another
COMPILED_MODULES = (
    "kernels/signatures.py",
    "kernels/inclusion.py",
    "kernels/vecmath.py",
    "kernels/monomials.py",
    "kernels/fourier_packet.py",
    "fourier/evaluate.py",
    "march/rays.py",
    "march/robust.py",
    "march/lanes.py",
    "march/packets.py",
    "march/skip.py",
    "kernels/pruned.py",
    "march/proven.py",
    "march/frustum.py",
    "march/roots.py",
    "march/cells.py",
    "mesh/cells.py",
    "mesh/unseen.py",
    "mesh/join.py",
    "mesh/distance.py",
    "shade.py",
    "camera.py",
    "app/sampling.py",
)  # every module with compiled code (tests/test_jitcache.py finds them): a change to any recompiles all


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


@functools.cache
def sources_digest() -> str:
    """One hash of the compiled modules' sources (read once a process: every cached decoration asks)."""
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


def cached_jit(**options):
    """numba's njit with cache=True, caching in the compiled sources' folder whoever imports the module.

    numba fixes a function's cache folder when it is decorated, so the
    folder is set for the decoration itself, not by whoever imports it.
    """

    def decorate(function):
        from numba import njit

        with compiled_modules():
            return njit(cache=True, **options)(function)

    return decorate


def borrowing(function=None, **options):
    """numba's njit (nogil, NumPy's error model) without reference counting, for compiled helpers that only
    borrow the arrays they are handed: they allocate none and return none, and the caller holds the references
    for the call's length.

    numba counts references to an array with atomic increments and
    decrements at each call and return that takes it; in per-ray and per-face
    helpers called millions of times a frame that took a quarter of the
    certified march (perf: NRT_incref, NRT_decref), and the counters' cache
    lines bounce between the threads that share the arrays. numba refuses to
    compile an allocation here (it needs the runtime), so a helper that starts
    to allocate must move to plain njit.

    `@borrowing` or `@borrowing(inline="always", ...)` (more njit options).
    """
    from numba import njit

    compile_ = njit(nogil=True, error_model="numpy", _nrt=False, **options)
    return compile_ if function is None else compile_(function)


# --- entry points: compiled once per machine, loaded after -------------------------------

ANNOUNCE_S = 1.0  # compiles expected to take longer than this are announced
ENTRIES: dict[str, Entry] = {}  # every entry point made in this process, by name: what `fsurf warmup` compiles


def _to_stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


announce: Callable[[str], None] | None = _to_stderr  # where the line about a first compile goes (None: nowhere)


class Entry:
    """One of fsurf's parallel compiled functions: its name, its Python function, its numba signature.

    `signature` is a function returning the signature (numba types are made
    only when needed). `estimate_s` is what compiling it took on a 2-core
    machine, the figure a first compile announces until this machine has
    timed its own (kept in the cache folder's compile_times.json). `parallel`
    False compiles it without numba's parfors: its caller runs it on threads
    of its own (numba's parallel lowering compiles the loop's body apart, with
    all it calls, which costs seconds more).
    """

    def __init__(
        self, name: str, function: Callable, signature: Callable, estimate_s: float = 5.0, parallel: bool = True
    ):
        self.name, self.function, self.signature, self.estimate_s = name, function, signature, estimate_s
        self.parallel = parallel
        self._loaded = None
        self._aside = None  # a child process compiling it (compile_aside), until load waits for it
        self._lock = threading.Lock()
        ENTRIES[name] = self

    @functools.cached_property
    def dispatcher(self):
        """numba's dispatcher, not compiled yet; its cache folder is fixed here, when numba sets up caching."""
        from numba import njit

        with compiled_modules():
            return njit(parallel=self.parallel, cache=True, nogil=True, error_model="numpy")(self.function)

    def cached(self) -> bool:
        """Whether numba's cache holds this entry's machine code for this machine (True when it cannot tell)."""
        if self._loaded is not None:
            return True
        try:  # numba's index of the function's cache file, looked up by the key numba itself uses
            cache = self.dispatcher._cache
            key = cache._index_key(self.signature(), self.dispatcher.targetctx.codegen())
            return key in cache._cache_file._load_index()
        except Exception:
            return True

    def expected_s(self) -> float:
        """How long compiling it should take here: this machine's last time, else the estimate."""
        return float(_compile_times().get(self.name, self.estimate_s))

    def compile_aside(self) -> bool:
        """Compile it in a child process while this one does other work, when it is not in the cache; says so.

        numba compiles on one core a process, so a machine's first render can
        compile the equation's kernels and the shader here while the marcher
        compiles beside them. `load` waits for the child, then loads what it
        cached (or compiles here, should the child have failed). True when a
        child was started.
        """
        with self._lock:
            if self._loaded is not None or self._aside is not None or self.cached():
                return False
            if announce is not None:
                announce(
                    f"compiling fsurf's {self.name} for this machine, once (≈{self.expected_s():.0f} s, beside the "
                    "equation's kernels; 'fsurf warmup' does it ahead)"
                )
            self._aside = subprocess.Popen(
                [sys.executable, "-c", _ASIDE, self.function.__module__, self.name],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )  # fmt: skip
            _ASIDE_CHILDREN.add(self._aside)
            return True

    def compiling_aside(self) -> bool:
        """Whether a child process started by `compile_aside` may still be compiling it."""
        return self._aside is not None

    def _wait_aside(self) -> None:
        """Wait for the child compiling it; Ctrl-C (or any error) here stops the child too."""
        child, self._aside = self._aside, None
        if child is None:
            return
        try:
            child.wait()
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
            _ASIDE_CHILDREN.discard(child)

    def load(self):
        """The compiled dispatcher: loaded from the cache, or compiled now (and timed, for the next estimate)."""
        with self._lock:
            if self._loaded is None:
                self._wait_aside()
                cold = not self.cached()
                start = time.perf_counter()
                with compiled_modules(), quick_loads():
                    self.dispatcher.compile(self.signature())
                self.dispatcher.disable_compile()  # as with a signature given up front: no other types
                if cold:
                    _record_compile_time(self.name, time.perf_counter() - start)
                self._loaded = self.dispatcher
            return self._loaded


# what a child started by Entry.compile_aside runs: the entry's module registers it, and it is compiled quietly
_ASIDE = (
    "import importlib, sys; from fsurf import jitcache; jitcache.announce = None; "
    "importlib.import_module(sys.argv[1]); jitcache.ENTRIES[sys.argv[2]].load()"
)
_ASIDE_CHILDREN: set = set()  # children still compiling; a process that leaves before waiting for them stops them


@atexit.register
def _stop_children() -> None:
    for child in list(_ASIDE_CHILDREN):
        if child.poll() is None:
            child.kill()


def prepare(entries) -> None:
    """Load `entries`; when some must be compiled first and that takes more than a second, say so once
    (entries compiling in a child already said so)."""
    entries = list(dict.fromkeys(entries))
    cold = [entry for entry in entries if not entry.compiling_aside() and not entry.cached()]
    seconds = sum(entry.expected_s() for entry in cold)
    if cold and seconds > ANNOUNCE_S and announce is not None:
        names = ", ".join(entry.name for entry in cold)
        announce(f"compiling fsurf's {names} for this machine, once (≈{seconds:.0f} s; 'fsurf warmup' does it ahead)")
    for entry in entries:
        entry.load()


def _times_path() -> Path:
    return cache_dir() / "compile_times.json"


def _compile_times() -> dict:
    try:
        return json.loads(_times_path().read_text())
    except (OSError, ValueError):
        return {}


def _record_compile_time(name: str, seconds: float) -> None:
    path = _times_path()
    partial = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with contextlib.suppress(OSError):  # only an estimate is lost
        path.parent.mkdir(parents=True, exist_ok=True)
        partial.write_text(json.dumps({**_compile_times(), name: round(seconds, 1)}, indent=1, sort_keys=True))
        os.replace(partial, path)  # whole, for a process reading it beside this one


# --- loading without numba's registry refresh ---------------------------------------------

_quick = threading.local()


@contextlib.contextmanager
def quick_loads():
    """While active (in this thread), numba loads cached machine code after starting only its runtime.

    numba's loader first refreshes its typing and target contexts: it imports
    and installs every registry of implementations it has, which compiling
    needs and loading does not (the machine code links against numba's C
    helpers and runtime, installed when the context starts, and its parallel
    runtime, started as the code is rebuilt). Compiling still refreshes
    first, in numba's compiler.

    Each compiled function comes with an environment whose globals are its
    module's namespace, so the loader imports that module. Only object-mode
    code reads those globals, and fsurf compiles none; for numba's own
    implementation modules not yet imported (numba.np.arrayobj, for the
    arrays a marcher allocates: 30-60 ms of a cached render) the environment
    gets a namespace of its own instead. FSURF_FULL_LOADS=1 turns this off.
    """
    if os.environ.get("FSURF_FULL_LOADS") or not _install_quick_loads():
        yield
        return
    before = getattr(_quick, "on", False)
    _quick.on = True
    try:
        yield
    finally:
        _quick.on = before


@functools.cache
def _install_quick_loads() -> bool:
    """Wrap numba's cache loader once; False when this numba's loader does not look as expected."""
    from numba.core import caching, environment
    from numba.core.runtime import rtsys

    full = caching.Cache.load_overload
    if not all(hasattr(caching.Cache, name) for name in ("_guard_against_spurious_io_errors", "_load_overload")):
        return False
    rebuild_env = getattr(environment, "_rebuild_env", None)
    if rebuild_env is None or not hasattr(environment.Environment, "_memo"):
        return False

    def _rebuild_env(modname, consts, env_name):
        """numba's _rebuild_env (what its pickles name), less the import of numba's implementation modules."""
        if not str(modname).startswith("numba.") or modname in sys.modules:
            return rebuild_env(modname, consts, env_name)
        env = environment.lookup_environment(env_name)
        if env is not None:
            return env
        env = environment.Environment({"__name__": modname})
        env.consts[:] = consts
        env.env_name = env_name
        environment.Environment._memo[env_name] = env  # as numba's does: the library that needs it holds it
        return env

    def load_overload(self, sig, target_context):
        if not getattr(_quick, "on", False):
            return full(self, sig, target_context)
        with self._guard_against_spurious_io_errors():
            rtsys.initialize(target_context)  # the runtime (NRT) the machine code calls
            # only while this load unpickles (under numba's compiler lock, so no other thread pickles meanwhile):
            # what numba writes to its cache still names its own _rebuild_env
            environment._rebuild_env = _rebuild_env
            try:
                return self._load_overload(sig, target_context)
            finally:
                environment._rebuild_env = rebuild_env

    caching.Cache.load_overload = load_overload
    return True
