"""Whether two meshes are the same surface: same vertices (to a tolerance) and the same triangles.

Meshes are compared as sets, whatever order they list their vertices in
(before :func:`scanner.fusion.meshing.canonical_order`, Open3D's TSDF gave
the same vertices in another order on every run: the largest vertex-by-index
difference between two runs of ``scanner reconstruct`` on one session was
0.09 m, the largest after matching 0). Each vertex is matched to its nearest
vertex in the other mesh (a k-d tree), the matching must be one-to-one both
ways, and the triangles, renumbered through it, must be the same triangles
with the same orientation.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from scanner.fusion.meshing import canonical_order


@dataclass(frozen=True)
class MeshDifference:
    """How two meshes differ.

    Attributes
    ----------
    vertices, triangles : tuple of int
        Counts in the first and in the second mesh.
    max_vertex_distance_m : float or None
        Largest distance of a vertex to its match (None: the counts differ).
    one_to_one : bool
        Every vertex's nearest vertex in the other mesh has it as its own nearest.
    same_triangles : bool
        The triangles, renumbered through the matching, are the other mesh's (orientation kept).
    """

    vertices: tuple[int, int]
    triangles: tuple[int, int]
    max_vertex_distance_m: float | None
    one_to_one: bool
    same_triangles: bool

    def identical(self, tolerance_m: float = 1e-9) -> bool:
        return (self.vertices[0] == self.vertices[1] and self.triangles[0] == self.triangles[1]
                and self.max_vertex_distance_m is not None and self.max_vertex_distance_m <= tolerance_m
                and self.one_to_one and self.same_triangles)

    def to_dict(self) -> dict:
        return asdict(self)


def mesh_difference(vertices_a: np.ndarray, triangles_a: np.ndarray, vertices_b: np.ndarray,
                    triangles_b: np.ndarray) -> MeshDifference:
    """Compare mesh A with mesh B (same frame and units)."""
    va, vb = np.asarray(vertices_a, float).reshape(-1, 3), np.asarray(vertices_b, float).reshape(-1, 3)
    ta, tb = np.asarray(triangles_a).reshape(-1, 3), np.asarray(triangles_b).reshape(-1, 3)
    counts = ((len(va), len(vb)), (len(ta), len(tb)))
    if len(va) != len(vb) or len(va) == 0:
        return MeshDifference(*counts, None, False, False)
    if np.array_equal(va, vb) and np.array_equal(ta, tb):
        # The same lists: identical, even where a mesh has two vertices at one position (which no
        # nearest-vertex matching can pair one-to-one; a 640 px session's mesh had one such pair).
        return MeshDifference(*counts, 0.0, True, True)
    d_ab, a_to_b = cKDTree(vb).query(va)
    _, b_to_a = cKDTree(va).query(vb)
    one_to_one = bool(np.array_equal(b_to_a[a_to_b], np.arange(len(va))))
    # Both triangle lists over B's vertices, in one canonical numbering: equal if they are the same triangles.
    same = one_to_one and len(ta) == len(tb) and bool(np.array_equal(canonical_order(vb, a_to_b[ta])[1],
                                                                     canonical_order(vb, tb)[1]))
    return MeshDifference(*counts, float(d_ab.max()), one_to_one, same)


def mesh_files_difference(path_a: str | os.PathLike, path_b: str | os.PathLike) -> MeshDifference:
    """:func:`mesh_difference` of two mesh files."""
    from scanner.io.ply import read_ply

    a, b = read_ply(path_a), read_ply(path_b)
    return mesh_difference(a.vertices, a.triangles, b.vertices, b.triangles)
