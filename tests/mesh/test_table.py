"""The Manifold Dual Contouring table (fsurf.mesh.table): one cycle per piece of a cell's patch."""

from __future__ import annotations

from fsurf.mesh.table import cell_tables, face_pairs


def test_table_has_one_cycle_per_patch_piece():
    components, component_of, _ = cell_tables()
    assert components[0] == components[255] == 0
    assert components[1] == 1 and (component_of[1] >= 0).sum() == 3  # one corner in: a triangle
    assert components[1 | 128] == 2  # opposite corners: two separate pieces
    # the ambiguous face joins its negative corners (0 and 3): each positive corner's edges pair up
    assert face_pairs(0b1001) == [(0, 3), (1, 2)]
    assert components[1 | 8] == 1  # so two negative corners on a face's diagonal are one piece
