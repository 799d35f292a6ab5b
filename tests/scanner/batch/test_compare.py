"""Mesh comparison: the same mesh in another vertex order is identical, and so is a mesh with two
vertices at one position compared with itself; a moved vertex or a flipped triangle is not."""

from __future__ import annotations

import numpy as np

from scanner.batch.compare import mesh_difference


def _tetrahedron() -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * 0.01
    t = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return v, t


def test_vertex_order_does_not_matter_but_positions_and_orientation_do():
    v, t = _tetrahedron()
    order = np.array([2, 0, 3, 1])
    inverse = np.argsort(order)
    assert mesh_difference(v, t, v[order], inverse[t]).identical(1e-9)
    moved = v.copy()
    moved[3, 2] += 1e-6
    assert not mesh_difference(v, t, moved, t).identical(1e-9)
    assert not mesh_difference(v, t, v, t[:, ::-1]).identical(1e-9)


def test_a_mesh_with_two_vertices_at_one_position_equals_itself():
    v, t = _tetrahedron()
    v = np.vstack([v, v[:1]])                                   # vertex 4 where vertex 0 is
    t = np.vstack([t, [[4, 1, 2]]])
    assert mesh_difference(v, t, v.copy(), t.copy()).identical(1e-9)
