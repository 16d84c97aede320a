"""fsurf: render implicit surfaces typed as equations.

    >>> import fsurf
    >>> r = fsurf.render("sin(x) sin(y) sin(z) = -0.1", width=64, height=64, bounds=(-5, 5))
    >>> r.save("eggcrate.png")
    >>> m = fsurf.mesh("x^2 + y^2 + z^2 = 1", bounds=(-1.5, 1.5), resolution=64)
    >>> m.vertices, m.faces, m.normals  # NumPy arrays; m.save("sphere.stl")

Importing fsurf costs NumPy alone: each render imports the stages it needs
(the parser and sympy, numba and the compiled marchers, OpenImageIO to
write), and the marchers are compiled on a machine's first render (or
loaded from numba's cache; fsurf.jitcache); the mesher on the first mesh.
"""

# the package fsurf.mesh (a docstring) before the function of that name: a later import of the
# package then finds it loaded and leaves the name fsurf.mesh to the function, as with fsurf.render
from fsurf import mesh as _mesh_package  # noqa: F401
from fsurf.app.mesh import Mesh, mesh
from fsurf.errors import FsurfError
from fsurf.render import Render, render  # binds fsurf.render to the function, not the module
from fsurf.version import __version__

del _mesh_package

__all__ = ["FsurfError", "Mesh", "Render", "mesh", "render", "__version__"]
