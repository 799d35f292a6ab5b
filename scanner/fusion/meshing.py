"""Clean-up of a fused mesh: drop floating pieces, fill holes, orient and compute normals.

The marching-cubes mesh from :mod:`scanner.fusion.tsdf` usually has small disconnected
pieces (noise, bits of the platform or background) and holes where no view saw
the surface (e.g. under the object). :func:`clean_mesh` removes the pieces,
closes holes up to a size with Open3D's hole filler (VTK's ``vtkFillHolesFilter``
underneath), makes the triangle winding face outwards and computes vertex
normals. :func:`mesh_stats` reports what the result is: whether it is
watertight is computed here from the edge topology, without Open3D's
self-intersection test (quadratic in the worst case, and a fused iso-surface
does not self-intersect).

Topology is computed in numpy on integer edge keys and with scipy's sparse
connected components: Open3D's ``cluster_connected_triangles`` and
``orient_triangles`` take seconds on a fused mesh of a million triangles, so
they are used only where nothing cheaper does the job.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import open3d as o3d
from scipy import sparse
from scipy.sparse import csgraph


@dataclass(frozen=True)
class MeshStats:
    """Topology and size of a triangle mesh.

    Attributes
    ----------
    vertices, triangles : int
    components : int
        Connected pieces (sharing vertices).
    boundary_edges : int
        Edges used by exactly one triangle (hole rims); 0 for a closed mesh.
    edge_manifold : bool
        No edge is used by more than two triangles.
    oriented : bool
        Neighbouring triangles have consistent winding (each directed edge used once).
    watertight : bool
        Closed (no boundary edges), edge-manifold and consistently oriented.
        Self-intersection is not checked.
    area_m2 : float
        Surface area, square metres.
    volume_m3 : float or None
        Enclosed volume, cubic metres, if the mesh is watertight; else None.
    euler_characteristic : int
        ``V - E + F`` of the surface (:func:`surface_topology`): 2 for a sphere, 0 for a torus.
    genus : int or None
        Handles, summed over the pieces; None if the mesh is not edge-manifold.
    boundary_loops : int
        Hole rims (closed loops of boundary edges).
    """

    vertices: int
    triangles: int
    components: int
    boundary_edges: int
    edge_manifold: bool
    oriented: bool
    watertight: bool
    area_m2: float
    volume_m3: float | None
    euler_characteristic: int = 0
    genus: int | None = None
    boundary_loops: int = 0

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        return asdict(self)


@dataclass(eq=False)
class CleanMesh:
    """Result of :func:`clean_mesh`.

    Attributes
    ----------
    vertices : (V, 3) float64
        Metres, in the frame of the input mesh.
    triangles : (T, 3) int64
        Counter-clockwise seen from outside.
    normals : (V, 3) float64
        Unit vertex normals, outward.
    stats : MeshStats
    removed_components : int
        Number of small pieces dropped.
    filled_triangles : int
        Triangles added by hole filling.
    colours : (V, 3) uint8 or None
        sRGB vertex colours, if the mesh was coloured (:func:`scanner.merge.register_and_fuse.fuse`).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    stats: MeshStats
    removed_components: int
    filled_triangles: int
    colours: np.ndarray | None = None


def _as_arrays(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (np.asarray(vertices, dtype=np.float64).reshape(-1, 3),
            np.asarray(triangles, dtype=np.int64).reshape(-1, 3))


def _legacy(vertices: np.ndarray, triangles: np.ndarray) -> o3d.geometry.TriangleMesh:
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices),
                                     o3d.utility.Vector3iVector(triangles.astype(np.int32)))


def _directed_edges(triangles: np.ndarray) -> np.ndarray:
    """(3T, 2) directed edges ``a -> b`` following each triangle's winding."""
    return np.stack([triangles, np.roll(triangles, -1, axis=1)], axis=-1).reshape(-1, 2)


def _keys(edges: np.ndarray, n_vertices: int) -> np.ndarray:
    return edges[:, 0] * n_vertices + edges[:, 1]


def _contains(sorted_keys: np.ndarray, keys: np.ndarray) -> np.ndarray:
    pos = np.clip(np.searchsorted(sorted_keys, keys), 0, max(len(sorted_keys) - 1, 0))
    return sorted_keys[pos] == keys if len(sorted_keys) else np.zeros(len(keys), dtype=bool)


def _is_oriented(triangles: np.ndarray, n_vertices: int) -> bool:
    """Each directed edge is used once: neighbouring triangles wind consistently."""
    keys = np.sort(_keys(_directed_edges(triangles), n_vertices))
    return not bool((keys[1:] == keys[:-1]).any())


def _triangle_components(triangles: np.ndarray, n_vertices: int) -> tuple[int, np.ndarray]:
    """Number of pieces (triangles sharing vertices) and each triangle's piece label."""
    e = _directed_edges(triangles)
    graph = sparse.coo_matrix((np.ones(len(e), dtype=np.int8), (e[:, 0], e[:, 1])),
                              shape=(n_vertices, n_vertices))
    _, vertex_label = csgraph.connected_components(graph, directed=False)
    tri_label = vertex_label[triangles[:, 0]]
    used, tri_label = np.unique(tri_label, return_inverse=True)
    return len(used), tri_label


def _surface_pieces(triangles: np.ndarray) -> tuple[int, np.ndarray]:
    """Number of surface pieces (triangles joined by shared *edges*) and each triangle's piece label.

    Unlike :func:`_triangle_components`, a piece that touches another at one vertex only (a
    pinch: marching cubes and hole filling leave tiny closed bubbles hanging off a surface like
    that) is a piece of its own, as :func:`surface_topology` counts it.
    """
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    nt = len(t)
    if nt == 0:
        return 0, np.zeros(0, np.int64)
    sides = np.stack([t, np.roll(t, -1, axis=1)], axis=-1).reshape(-1, 2)
    key = np.minimum(sides[:, 0], sides[:, 1]) * (int(t.max()) + 1) + np.maximum(sides[:, 0], sides[:, 1])
    order = np.argsort(key, kind="stable")
    same = key[order][1:] == key[order][:-1]          # consecutive sides of one edge: join their triangles
    a, b = order[:-1][same] // 3, order[1:][same] // 3
    graph = sparse.coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(nt, nt))
    return csgraph.connected_components(graph, directed=False)


def compact(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop degenerate triangles and vertices no triangle uses; renumber."""
    v, t = _as_arrays(vertices, triangles)
    t = t[(t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])]
    used, inverse = np.unique(t, return_inverse=True)
    return v[used], inverse.reshape(-1, 3).astype(np.int64)


def canonical_order(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same mesh with vertices sorted by (x, y, z) and triangles sorted, winding kept.

    Open3D's parallel voxel hash map extracts the same surface in a different vertex order
    from run to run; everything order-dependent downstream (hole filling, the evaluation's
    seeded area sampling, the bytes of ``mesh.ply``) then varies in its last digits. In
    canonical order a reconstruction is reproducible byte for byte. Each triangle is rotated
    (not permuted) to start at its smallest index, so its orientation is unchanged.
    """
    v, t = _as_arrays(vertices, triangles)
    if len(v) == 0:
        return v, t
    order = np.lexsort((v[:, 2], v[:, 1], v[:, 0]))
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    t = rank[t]
    shift = np.argmin(t, axis=1)
    t = np.take_along_axis(t, (shift[:, None] + np.arange(3)[None, :]) % 3, axis=1)
    t = t[np.lexsort((t[:, 2], t[:, 1], t[:, 0]))] if len(t) else t
    return v[order], t


def triangle_areas(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(T,) area of each triangle, square metres."""
    v, t = _as_arrays(vertices, triangles)
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def _signed_volumes(v: np.ndarray, t: np.ndarray, labels: np.ndarray, n: int) -> np.ndarray:
    """Divergence-theorem volume of each piece, about the piece's centroid (reduces round-off)."""
    count = np.bincount(labels, minlength=n)[:, None]
    centre = np.stack([np.bincount(labels, weights=v[t].mean(axis=1)[:, k], minlength=n)
                       for k in range(3)], axis=1) / np.maximum(count, 1)
    a, b, c = (v[t[:, k]] - centre[labels] for k in range(3))
    return np.bincount(labels, weights=np.einsum("ij,ij->i", a, np.cross(b, c)), minlength=n) / 6.0


def signed_volume(vertices: np.ndarray, triangles: np.ndarray) -> float:
    """Divergence-theorem volume, cubic metres: positive if the winding faces outwards (closed meshes)."""
    v, t = _as_arrays(vertices, triangles)
    if t.size == 0:
        return 0.0
    return float(_signed_volumes(v, t, np.zeros(len(t), dtype=np.int64), 1)[0])


def remove_small_components(vertices: np.ndarray, triangles: np.ndarray, *,
                            min_area_fraction: float = 0.05) -> tuple[np.ndarray, np.ndarray, int]:
    """Keep only surface pieces with at least ``min_area_fraction`` of the largest piece's area.

    Pieces are joined by shared edges (:func:`_surface_pieces`), so a small closed bubble
    pinched onto the surface at one vertex is dropped too.

    Returns
    -------
    vertices, triangles
        The kept mesh (compacted).
    removed : int
        Number of pieces dropped.
    """
    v, t = _as_arrays(vertices, triangles)
    if t.size == 0:
        return v[:0], t, 0
    n, labels = _surface_pieces(t)
    areas = np.bincount(labels, weights=triangle_areas(v, t), minlength=n)
    keep = areas >= min_area_fraction * areas.max()
    v, t = compact(v, t[keep[labels]])
    return v, t, int((~keep).sum())


def boundary_loops(triangles: np.ndarray) -> list[np.ndarray]:
    """Simple closed loops of boundary edges, as vertex indices in the winding's direction.

    A boundary edge is a directed edge ``a -> b`` of a triangle whose reverse
    ``b -> a`` no triangle has. In a consistently oriented mesh as many boundary
    edges leave each vertex as enter it, so the edges split into cycles; a rim
    that touches itself at a vertex is split there, so no loop repeats a vertex.
    """
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    n = int(t.max(initial=-1)) + 1
    e = _directed_edges(t)
    keys = np.sort(_keys(e, n))
    edges = e[~_contains(keys, _keys(e[:, ::-1], n))]
    outgoing: dict[int, list[int]] = {}
    for a, b in edges.tolist():
        outgoing.setdefault(a, []).append(b)
    loops = []
    while outgoing:
        path = [next(iter(outgoing))]
        where = {path[0]: 0}
        while path:
            here = path[-1]
            if here not in outgoing:  # open chain: winding inconsistent here; drop it
                break
            nxt = outgoing[here].pop()
            if not outgoing[here]:
                del outgoing[here]
            if nxt in where:  # closed a cycle: emit it, keep walking from its start
                i = where[nxt]
                loops.append(np.array(path[i:], dtype=np.int64))
                for vtx in path[i + 1:]:
                    del where[vtx]
                path = path[: i + 1]
                if i == 0 and path[0] not in outgoing:
                    break
            else:
                where[nxt] = len(path)
                path.append(nxt)
    return loops


def _fan_fill(vertices: np.ndarray, triangles: np.ndarray, *,
              max_hole_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Close each boundary loop up to the size limit with a fan around its centroid (a new vertex)."""
    v, t = [vertices], [triangles]
    n_vertices = len(vertices)
    for loop in boundary_loops(triangles):
        if len(loop) < 3:
            continue
        ring = vertices[loop]
        centre = ring.mean(axis=0)
        if np.linalg.norm(ring - centre, axis=1).max() > max_hole_radius_m:
            continue
        if len(loop) == 3:
            t.append(loop[::-1].reshape(1, 3))
            continue
        # Boundary edge a -> b belongs to an existing triangle; the new one runs b -> a.
        t.append(np.stack([np.roll(loop, -1), loop, np.full_like(loop, n_vertices)], axis=1))
        v.append(centre[None])
        n_vertices += 1
    return np.concatenate(v), np.concatenate(t).astype(np.int64)


def _repair_vtk_winding(t: np.ndarray, filled: np.ndarray, n_vertices: int) -> np.ndarray | None:
    """Flip VTK's hole patches that wind against the mesh; None if the result is still inconsistent."""
    if len(filled) < len(t) or not np.array_equal(filled[: len(t)], t):
        return None  # VTK reordered the mesh: the patches cannot be told apart
    new = filled[len(t):].copy()
    if len(new):
        n, labels = _triangle_components(new, n_vertices)
        old = np.sort(_keys(_directed_edges(t), n_vertices))
        e = _directed_edges(new)
        patch = np.repeat(labels, 3)
        clash = np.bincount(patch, weights=_contains(old, _keys(e, n_vertices)), minlength=n)
        agree = np.bincount(patch, weights=_contains(old, _keys(e[:, ::-1], n_vertices)), minlength=n)
        flip = (clash > agree)[labels]
        new[flip] = new[flip][:, ::-1]
    out = np.concatenate([t, new])
    return out if _is_oriented(out, n_vertices) else None


def fill_holes(vertices: np.ndarray, triangles: np.ndarray, *,
               max_hole_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Close holes whose rim fits in a sphere of radius ``max_hole_radius_m``.

    First Open3D's tensor ``TriangleMesh.fill_holes`` (VTK's filler, which
    triangulates the rim itself). In Open3D 0.20 it winds some of its patches
    the wrong way round, so those are flipped; if the winding is still
    inconsistent, VTK's result is discarded. VTK also leaves some rims open
    (e.g. ones pinched at a vertex): the rims that remain are closed by a fan
    of triangles around the rim's centroid. A fan over a strongly curved or
    ragged rim folds and overstates the area, so keep the limit to holes that
    are roughly flat. Larger holes stay open; check :func:`mesh_stats`.
    """
    v, t = _as_arrays(vertices, triangles)
    if t.size == 0:
        return v, t
    # Keep both meshes alive until the result is copied: in Open3D 0.20 the result
    # can share memory with its source, and reads after either is freed give garbage.
    source = o3d.t.geometry.TriangleMesh(o3d.core.Tensor(v), o3d.core.Tensor(t))
    filled = source.fill_holes(hole_size=float(max_hole_radius_m))
    fv, ft = filled.vertex.positions.numpy().copy(), filled.triangle.indices.numpy().copy()
    del filled, source
    if len(fv) == len(v) and np.array_equal(fv, v):
        repaired = _repair_vtk_winding(t, ft.astype(np.int64), len(v))
        if repaired is not None:
            t = repaired
    return _fan_fill(v, t, max_hole_radius_m=max_hole_radius_m)


def orient_outward(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Triangles with consistent winding, counter-clockwise seen from outside.

    If the winding is inconsistent it is made consistent with Open3D's
    ``orient_triangles`` (slow; fused meshes are consistent already). Then each
    piece whose signed volume is negative is flipped; for an open piece this is
    the volume of the cone from its centroid, the natural choice for a scan of
    a solid object seen from outside.
    """
    v, t = _as_arrays(vertices, triangles)
    if t.size == 0:
        return t
    t = t.copy()
    if not _is_oriented(t, len(v)):
        mesh = _legacy(v, t)
        if mesh.orient_triangles():
            t = np.asarray(mesh.triangles).astype(np.int64)
    n, labels = _triangle_components(t, len(v))
    flip = (_signed_volumes(v, t, labels, n) < 0)[labels]
    t[flip] = t[flip][:, ::-1]
    return t


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(V, 3) unit vertex normals: area-weighted sums of face normals, following the winding."""
    v, t = _as_arrays(vertices, triangles)
    face = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])  # length = 2 * area
    n = np.zeros_like(v)
    for k in range(3):
        for axis in range(3):
            n[:, axis] += np.bincount(t[:, k], weights=face[:, axis], minlength=len(v))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def surface_topology(triangles: np.ndarray) -> tuple[int, int | None, int, int]:
    """Euler characteristic, genus, pieces and boundary loops of the surface the triangles make.

    Computed on the surface as a 2-manifold: pieces are joined by shared *edges*
    (not by a vertex two sheets merely touch at), and a vertex where the fan of
    triangles around it splits into several wedges (a pinch) counts once per
    wedge, so a pinch does not change the genus. ``chi = V - E + F`` on that
    surface and ``genus = (2 pieces - chi - loops) / 2``; the genus is None if
    an edge has more than two triangles (no surface).
    """
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    nt = len(t)
    if nt == 0:
        return 0, 0, 0, 0
    sides = np.stack([t, np.roll(t, -1, axis=1)], axis=-1).reshape(-1, 2)   # side k of triangle k // 3
    lo, hi = np.minimum(sides[:, 0], sides[:, 1]), np.maximum(sides[:, 0], sides[:, 1])
    key = lo * (int(t.max()) + 1) + hi
    order = np.argsort(key, kind="stable")
    k_sorted = key[order]
    _, first, counts = np.unique(k_sorted, return_index=True, return_counts=True)
    n_edges = len(counts)
    if (counts > 2).any():
        manifold = False
    else:
        manifold = True
    # Corners: (triangle, vertex slot); corner c = 3 * tri + slot; side k runs from slot k % 3 to (k + 1) % 3.
    shared = first[counts == 2]
    s1, s2 = order[shared], order[shared + 1]
    tri1, tri2 = s1 // 3, s2 // 3
    a1, b1 = s1, 3 * tri1 + (s1 % 3 + 1) % 3         # corners of side s1: its start and end vertex
    a2, b2 = s2, 3 * tri2 + (s2 % 3 + 1) % 3
    same = sides[s1, 0] == sides[s2, 0]               # both sides start at the same vertex (inconsistent winding)
    ca = np.where(same, a2, b2)                       # the corner of triangle 2 at side 1's start vertex
    cb = np.where(same, b2, a2)
    joins = np.concatenate([np.stack([a1, ca], 1), np.stack([b1, cb], 1)])
    corners = 3 * nt
    graph = sparse.coo_matrix((np.ones(len(joins), np.int8), (joins[:, 0], joins[:, 1])), shape=(corners, corners))
    n_wedges, wedge = csgraph.connected_components(graph, directed=False)
    tri_graph = sparse.coo_matrix((np.ones(len(tri1), np.int8), (tri1, tri2)), shape=(nt, nt))
    pieces, _ = csgraph.connected_components(tri_graph, directed=False)
    chi = n_wedges - n_edges + nt
    boundary = order[first[counts == 1]]
    loops = 0
    if len(boundary):
        ends = np.stack([wedge[boundary], wedge[3 * (boundary // 3) + (boundary % 3 + 1) % 3]], axis=1)
        used, ends = np.unique(ends, return_inverse=True)
        ends = ends.reshape(-1, 2)
        bgraph = sparse.coo_matrix((np.ones(len(ends), np.int8), (ends[:, 0], ends[:, 1])),
                                   shape=(len(used), len(used)))
        loops, _ = csgraph.connected_components(bgraph, directed=False)
    genus = (2 * pieces - chi - loops) // 2 if manifold else None
    return int(chi), genus, int(pieces), int(loops)


def mesh_stats(vertices: np.ndarray, triangles: np.ndarray) -> MeshStats:
    """Counts, topology, area and (if watertight) volume of a mesh."""
    v, t = _as_arrays(vertices, triangles)
    if t.size == 0:
        return MeshStats(len(v), 0, 0, 0, True, True, False, 0.0, None)
    e = _directed_edges(t)
    _, counts = np.unique(np.minimum(e[:, 0], e[:, 1]) * len(v) + np.maximum(e[:, 0], e[:, 1]),
                          return_counts=True)
    boundary = int((counts == 1).sum())
    edge_manifold = bool((counts <= 2).all())
    oriented = _is_oriented(t, len(v))
    watertight = boundary == 0 and edge_manifold and oriented
    components, _ = _triangle_components(t, len(v))
    area = float(triangle_areas(v, t).sum())
    volume = abs(signed_volume(v, t)) if watertight else None
    euler, genus, _, loops = surface_topology(t)
    return MeshStats(len(v), len(t), components, boundary, edge_manifold, oriented, watertight, area, volume,
                     int(euler), genus, loops)


def clean_mesh(vertices: np.ndarray, triangles: np.ndarray, *, min_area_fraction: float = 0.05,
               max_hole_radius_m: float | None = 0.05) -> CleanMesh:
    """Remove small pieces, fill holes, orient outwards and compute normals.

    Parameters
    ----------
    vertices : (V, 3) array
        Metres.
    triangles : (T, 3) int array
    min_area_fraction : float
        Pieces with less than this fraction of the largest piece's area are dropped.
    max_hole_radius_m : float or None
        Holes up to this bounding-sphere radius are filled; None leaves holes open.
    """
    v, t = compact(vertices, triangles)
    v, t, removed = remove_small_components(v, t, min_area_fraction=min_area_fraction)
    n_before = len(t)
    if max_hole_radius_m is not None and len(t):
        v, t = fill_holes(v, t, max_hole_radius_m=max_hole_radius_m)
    filled = len(t) - n_before
    t = orient_outward(v, t)
    return CleanMesh(v, t, vertex_normals(v, t), mesh_stats(v, t), removed, filled)
