"""fsurf: render implicit surfaces typed as equations.

    >>> import fsurf
    >>> r = fsurf.render("sin(x) sin(y) sin(z) = -0.1", width=64, height=64, bounds=(-5, 5))
    >>> r.save("eggcrate.png")
    >>> m = fsurf.mesh("x^2 + y^2 + z^2 = 1", bounds=(-1.5, 1.5), resolution=64)
    >>> m.vertices, m.faces, m.normals  # NumPy arrays; m.save("sphere.stl")

Importing fsurf costs nothing but this file: `fsurf.render` and `fsurf.mesh` load their
stages on first use (the parser and sympy, numba and the compiled marchers, OpenImageIO to
write), so that `fsurf --version`, or a command that `fsurf serve` runs, starts at once. The
marchers are compiled on a machine's first render (or loaded from numba's cache;
fsurf.jitcache); the mesher on the first mesh.
"""

import importlib
import os
import types

from fsurf.errors import FsurfError
from fsurf.version import __version__

# The certified marcher runs on threads of its own beside numba's OpenMP workers (the parallel loops of the
# shader, the camera and the packet marcher), and libgomp's workers spin for a while after each loop by
# default, taking a core from it on a 2-core machine: the default method's march at 160² took 10-45% longer
# (bench/RESULTS.md §8). Set before numba loads libgomp (its first parallel loop); a user's setting stays.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# the API's names → the module that defines each
_API = {"render": "fsurf.render", "Render": "fsurf.render", "mesh": "fsurf.app.mesh", "Mesh": "fsurf.app.mesh"}

__all__ = ["FsurfError", "Mesh", "Render", "mesh", "render", "__version__"]


class _Package(types.ModuleType):
    """fsurf itself, where `render` and `mesh` name the functions even though modules bear those names too.

    Importing the module fsurf.render (or the package fsurf.mesh) makes Python bind it as an
    attribute of fsurf; that binding is refused, so `fsurf.render` stays the function (the
    modules are in sys.modules, where imports find them).
    """

    def __getattr__(self, name):
        if name not in _API:
            raise AttributeError(f"module 'fsurf' has no attribute '{name}'")
        value = getattr(importlib.import_module(_API[name]), name)
        types.ModuleType.__setattr__(self, name, value)
        return value

    def __setattr__(self, name, value):
        if name in _API and isinstance(value, types.ModuleType):
            return
        types.ModuleType.__setattr__(self, name, value)

    def __dir__(self):
        return sorted({*super().__dir__(), *_API})


import sys  # noqa: E402

sys.modules[__name__].__class__ = _Package
del sys
