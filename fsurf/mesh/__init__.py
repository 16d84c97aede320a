"""surface and interval kernels over a box of cells → triangles on F = 0; triangles → distances on a grid.

The compiled core of meshing, no I/O (fsurf.app.mesh drives it, trimesh writes the files):

- table: corner signs → the pieces of a cell's patch (the Manifold Dual Contouring table, derived from a face rule);
- cells: one block's work: interval octree, corner samples, edge crossings, QEF vertices on F = 0, quads and fans;
- join: vertex keys → vertex numbers, quads split into triangles, in one parallel pass;
- distance: a closed mesh's signed distance at the nodes of a grid (`fsurf sample model.stl`).
"""
