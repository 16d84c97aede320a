"""fsurf: render implicit surfaces typed as equations.

    >>> import fsurf
    >>> r = fsurf.render("sin(x) sin(y) sin(z) = -0.1", width=64, height=64, bounds=(-5, 5))
    >>> r.save("eggcrate.png")

Importing fsurf costs NumPy alone: each render imports the stages it needs
(the parser and sympy, numba and the compiled marchers, OpenImageIO to
write), and the marchers are compiled on a machine's first render (or
loaded from numba's cache; fsurf.jitcache).
"""

from fsurf.errors import FsurfError
from fsurf.render import Render, render  # binds fsurf.render to the function, not the module
from fsurf.version import __version__

__all__ = ["FsurfError", "Render", "render", "__version__"]
