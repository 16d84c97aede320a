"""fsurf: render implicit surfaces typed as equations.

    >>> import fsurf
    >>> r = fsurf.render("sin(x) sin(y) sin(z) = -0.1", width=64, height=64, bounds=(-5, 5))
    >>> r.save("eggcrate.png")
    >>> m = fsurf.mesh("x^2 + y^2 + z^2 = 1", bounds=(-1.5, 1.5), resolution=64)
    >>> m.vertices, m.faces, m.normals  # NumPy arrays; m.save("sphere.stl")

OpenImageIO and prompt_toolkit load on first use; the marcher is compiled on
the first render (or loaded from numba's cache), the mesher on the first mesh.
"""

# the package fsurf.mesh (a docstring) before the function of that name: a later import of the
# package then finds it loaded and leaves the name fsurf.mesh to the function, as with fsurf.render
from fsurf import mesh as _mesh_package  # noqa: F401
from fsurf.app.mesh import Mesh, mesh
from fsurf.errors import FsurfError
from fsurf.jitcache import compiled_modules
from fsurf.version import __version__

with compiled_modules():  # numba caches the marchers under their sources' hash (see fsurf.jitcache)
    from fsurf.render import Render, render  # binds fsurf.render to the function, not the module

del _mesh_package

__all__ = ["FsurfError", "Mesh", "Render", "mesh", "render", "__version__"]
