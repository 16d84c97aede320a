"""Generated kernel source → an imported module, through the on-disk cache where numba keeps its machine code.

numba cannot cache functions made with `exec`, so generated source is written
to the cache folder under a name made from the hash of its code and imported
from there: the same source in a new process finds numba's cache beside the
file and loads in milliseconds. Comment lines (the equation as typed,
parameter names, notes) are left out of the hash, so two equations that
compile to the same code share one entry, and a comment can never stand for
code: the hash is of every line Python runs. The comment lines that name the
modules a kernel calls (their source hashes: inclusion functions, the fourier
evaluator) and the kernel format stay in.
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
import sys
import threading
from pathlib import Path

from fsurf.atomic import atomic_write
from fsurf.errors import FsurfError
from fsurf.jitcache import cache_dir, quick_loads

_lock = threading.RLock()
_modules: dict[str, object] = {}

# Comment lines that are part of what a kernel is: the source hashes of the modules it calls, its format.
KEYED = ("# evaluator:", "# inclusion functions:", "# kernel format")
_LINES = re.compile(r"\r\n|\r|\n")  # exactly the line breaks Python's tokenizer knows


def code_of(source: str) -> str:
    """The generated source less its comment lines (but KEYED): what names its cache entry.

    Lines are split where Python splits them, so every line Python runs is
    in the hash, and a line left out starts with '#' for Python too (generated
    code has no strings that span lines): only comments are ever left out.
    """
    return "\n".join(
        line for line in _LINES.split(source) if not line.lstrip(" \t\f").startswith("#") or line.startswith(KEYED)
    )


def digest(source: str) -> str:
    """The cache name of generated source: a hash of its code."""
    return hashlib.sha256(code_of(source).encode()).hexdigest()[:20]


def _write_source(folder: Path, path: Path, source: str) -> None:
    """Write the source once, atomically, so a concurrent process never reads half a file.

    A file already there with the same code is kept as it is, whatever scene
    its header describes: rewriting it would make numba compile it again.
    """
    try:
        if path.exists() and code_of(path.read_text(encoding="utf-8", errors="replace")) == code_of(source):
            return
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise FsurfError(f"cannot write the kernel cache in '{folder}': {err.strerror}") from None
    atomic_write(path, source, sync=False)


def _import(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's cache looks the module up by name
    try:
        with quick_loads():  # its @njit with a signature loads (or compiles) the kernel as the module runs
            spec.loader.exec_module(module)
    except Exception:
        del sys.modules[name]
        raise
    return module


def load_generated(source: str, kind: str):
    """Import generated source through the disk cache: `kind` names the file (k_…, interval_…, poly_…).

    The same source in a new process finds numba's cache beside the file; a
    damaged entry is thrown away and compiled afresh.
    """
    key = digest(source)
    with _lock:
        if key in _modules:
            return _modules[key]
        folder = cache_dir() / "kernels"
        path = folder / f"{kind}_{key}.py"
        _write_source(folder, path, source)
        try:
            module = _import(f"fsurf_{kind}_{key}", path)
        except Exception:
            # a corrupted or truncated cache entry (numba's index or data, or the
            # source): throw this kernel's entries away and compile it afresh
            for stale in (folder / "__pycache__").glob(f"{kind}_{key}.*"):
                stale.unlink(missing_ok=True)
            path.unlink(missing_ok=True)
            _write_source(folder, path, source)
            module = _import(f"fsurf_{kind}_{key}", path)
        _modules[key] = module
        return module


def from_disk(dispatcher, signature) -> bool:
    """Load `signature`'s machine code from numba's cache into `dispatcher`; False when it is not there.

    numba's Dispatcher.compile loads from the cache when it can and compiles
    otherwise; this asks the cache alone (numba's own `_cache.load_overload`,
    then the same registration compile does), so a render never waits for a
    compile it did not ask for (a packet kernel's decorator has no signature).
    """
    from numba.core.compiler_lock import global_compiler_lock

    with global_compiler_lock:
        if dispatcher.overloads:
            return True
        with quick_loads():  # no registry refresh: loading needs none (fsurf.jitcache.quick_loads)
            cres = dispatcher._cache.load_overload(signature, dispatcher.targetctx)
        if cres is None:
            return False
        dispatcher._cache_hits[signature] += 1
        dispatcher.targetctx.insert_user_function(cres.entry_point, cres.fndesc, [cres.library])
        dispatcher.add_overload(cres)
        return True


def load_recorded(kind: str, key: str):
    """The module of a kernel the cache holds under `key` (a render plan names it), or None where it cannot be trusted.

    Its source must be in the cache folder and hash to `key` (a file changed
    or damaged since the plan was written does not), and import: then numba
    loads its machine code from beside it, or compiles it from the file. No
    generator, and no sympy, is needed.
    """
    with _lock:
        if key in _modules:
            return _modules[key]
        path = cache_dir() / "kernels" / f"{kind}_{key}.py"
        try:
            source = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            return None
        if digest(source) != key:
            return None
        try:
            module = _import(f"fsurf_{kind}_{key}", path)
        except Exception:
            return None  # a damaged entry: the plan is rebuilt, and load_generated writes it afresh
        _modules[key] = module
        return module
