"""Mesh topology: Euler characteristic and genus, and removing the small handles fusion makes.

A fused iso-surface can get *spurious handles*: where two sheets of the
surface come within a voxel or two of each other (a thin wall, a narrow gap
between a rim and the body, a crease the views barely resolve), noise in the
signed distances can join them through a tiny tube, or punch a tiny tunnel
through a thin wall. Each adds one to the genus, so a vase (genus 0) comes out
as a genus-2 surface, which no geometric error figure shows but a slicer, a
simulation or a volume computation does.

:func:`remove_small_handles` finds and removes them (after Guskov & Wood 2001,
"Topological noise removal", and Wood et al. 2004, who look for handles in
small neighbourhoods, since a spurious handle is small and a real one is not):

1. **Where.** The surface is cut into cubic cells of half the largest
   spurious loop (on two grids, offset by half a cell, so that a handle near
   a cell face lies inside a cell of the other grid); each cell's patch of
   triangles is split into connected pieces, and a piece whose Euler
   characteristic is below 1 (not a disk) holds a non-contractible loop: a
   handle or a tunnel, or a thin tube crossing the cell.
2. **Its loop.** Inside such a piece, a tree-cotree decomposition (Eppstein
   2003): a shortest-path tree from the piece's centre, a spanning tree of the
   dual graph over the remaining edges (the piece's rim counts as one dual
   vertex), and every edge in neither closes one generating loop; the
   shortest of them is taken.
3. **Cut and cap.** A loop no longer than ``max_loop_m`` is cut out (the
   triangles touching it are removed, which leaves two small rims if it went
   around a handle) and each new rim is capped by a fan about its centroid.
   The result is kept only if the genus fell without new pieces or holes; a
   loop that separates the surface (around a thin tube that is really there)
   does not lower the genus and is left alone. Each try costs a topology pass
   over the whole mesh, so at most ``4 genus + 8`` loops are tried.

Real handles (a cup's) have loops far longer than a few voxels and are kept.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from scanner.fusion import meshing

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Topology:
    """Euler characteristic, genus, pieces and hole rims of a mesh (see :class:`meshing.MeshStats`)."""

    euler_characteristic: int
    genus: int | None
    components: int
    boundary_loops: int


def topology(vertices: np.ndarray, triangles: np.ndarray) -> Topology:
    """The mesh's topology figures."""
    s = meshing.mesh_stats(vertices, triangles)
    return Topology(s.euler_characteristic, s.genus, s.components, s.boundary_loops)


def _edges(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges (E, 2) and, per triangle side (3T,), its edge index."""
    e = np.stack([t, np.roll(t, -1, axis=1)], axis=-1).reshape(-1, 2)
    lo, hi = e.min(axis=1), e.max(axis=1)
    n = int(t.max(initial=0)) + 1
    unique, inverse = np.unique(lo * n + hi, return_inverse=True)
    return np.stack([unique // n, unique % n], axis=1), inverse.ravel()


def _candidate_pieces(v: np.ndarray, t: np.ndarray, cell_m: float) -> list[np.ndarray]:
    """Triangle index sets of cell pieces that are not disks (Euler characteristic < 1), most handles first."""
    edges, side_edge = _edges(t)
    n_v = int(t.max(initial=0)) + 1
    centroid = v[t].mean(axis=1)
    tri_of_side = np.repeat(np.arange(len(t)), 3)
    order = np.argsort(side_edge, kind="stable")
    se, ts = side_edge[order], tri_of_side[order]
    pair = np.flatnonzero(se[1:] == se[:-1])
    a, b = ts[pair], ts[pair + 1]
    found = []
    for offset in (0.0, 0.5):
        cell = np.floor(centroid / cell_m + offset).astype(np.int64)
        cell -= cell.min(axis=0)
        span = cell.max(axis=0) + 1
        cell_id = (cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2]
        # Triangles sharing an edge within the same cell are joined.
        same = cell_id[a] == cell_id[b]
        graph = sparse.coo_matrix((np.ones(int(same.sum()), np.int8), (a[same], b[same])), shape=(len(t), len(t)))
        _, piece = csgraph.connected_components(graph, directed=False)
        # Euler characteristic of each piece: V - E + F.
        f = np.bincount(piece)
        side_piece = np.repeat(piece.astype(np.int64), 3)
        e_count = np.bincount(np.unique(side_piece * len(edges) + side_edge) // len(edges), minlength=len(f))
        v_count = np.bincount(np.unique(side_piece * n_v + t.ravel()) // n_v, minlength=len(f))
        chi = v_count - e_count + f
        bad = np.flatnonzero(chi < 1)
        if len(bad):
            members = np.argsort(piece, kind="stable")
            starts = np.concatenate([[0], np.cumsum(f)])
            found += [(int(chi[p]), members[starts[p]:starts[p + 1]]) for p in bad]
    # A handle inside a cell leaves a piece of chi <= -1; a tube crossing it (real or not) an annulus, chi = 0.
    found.sort(key=lambda c: (c[0], len(c[1])))
    return [tris for _, tris in found]


def _shortest_loop(v: np.ndarray, t: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, float] | None:
    """The shortest tree-cotree generating loop of a patch: (global vertex indices, length) or None."""
    pt = t[tris]
    verts, local = np.unique(pt, return_inverse=True)
    local = local.reshape(-1, 3)
    e, side_edge = _edges(local)
    length = np.linalg.norm(v[verts[e[:, 0]]] - v[verts[e[:, 1]]], axis=1)
    nv, ne, nf = len(verts), len(e), len(local)
    g = sparse.coo_matrix((length, (e[:, 0], e[:, 1])), shape=(nv, nv)).tocsr()
    centre = v[verts].mean(axis=0)
    root = int(np.argmin(np.linalg.norm(v[verts] - centre, axis=1)))
    dist, pred = csgraph.dijkstra(g, directed=False, indices=root, return_predecessors=True)
    if not np.isfinite(dist).all():
        return None
    in_tree = np.zeros(ne, bool)
    child = np.flatnonzero(pred >= 0)
    key = {(min(a, b), max(a, b)): k for k, (a, b) in enumerate(e.tolist())}
    for c in child:
        in_tree[key[(min(c, pred[c]), max(c, pred[c]))]] = True
    # Dual graph: faces, plus one vertex for the rim; an edge not in the tree joins its two faces.
    tri_of_side = np.repeat(np.arange(nf), 3)
    users: list[list[int]] = [[] for _ in range(ne)]
    for s, ed in zip(tri_of_side.tolist(), side_edge.tolist()):
        users[ed].append(s)
    rim = nf
    da, db, dk = [], [], []
    for k in np.flatnonzero(~in_tree):
        u = users[k]
        if len(u) == 2:
            da.append(u[0])
            db.append(u[1])
        elif len(u) == 1:
            da.append(u[0])
            db.append(rim)
        else:
            continue  # not manifold here: not a dual edge
        dk.append(k)
    if not dk:
        return None
    # One dual edge per pair of dual vertices (two faces can share two edges, or meet the rim twice).
    pairs = np.sort(np.stack([da, db], axis=1), axis=1)
    _, first = np.unique(pairs, axis=0, return_index=True)
    first = np.sort(first)
    dual = sparse.coo_matrix((first.astype(float) + 1, (pairs[first, 0], pairs[first, 1])),
                             shape=(nf + 1, nf + 1)).tocsr()
    cotree = csgraph.minimum_spanning_tree(dual).tocoo()
    in_cotree = np.zeros(ne, bool)
    in_cotree[np.asarray(dk)[cotree.data.astype(np.int64) - 1]] = True
    leftover = np.flatnonzero(~in_tree & ~in_cotree)
    best = None
    for k in leftover:
        a, b = int(e[k, 0]), int(e[k, 1])
        if len(users[k]) != 2:
            continue
        pa, pb = [a], [b]
        while pred[pa[-1]] >= 0:
            pa.append(int(pred[pa[-1]]))
        while pred[pb[-1]] >= 0:
            pb.append(int(pred[pb[-1]]))
        sa = set(pa)
        lca = next(x for x in pb if x in sa)
        loop = pa[:pa.index(lca) + 1][::-1] + pb[:pb.index(lca)]  # lca ... a, b ... (before lca)
        total = dist[a] + dist[b] + length[k] - 2 * dist[lca]
        if len(loop) >= 3 and (best is None or total < best[1]):
            best = (verts[np.array(loop)], float(total))
    return best


def _cut_and_cap(v: np.ndarray, t: np.ndarray, loop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Remove the triangles touching ``loop`` and close the rims that leaves with fans (new centre vertices)."""
    touching = np.isin(t, loop).any(axis=1)
    band = np.unique(t[touching])
    kept = t[~touching]
    new_v, new_t = [v], [kept]
    n = len(v)
    for rim in meshing.boundary_loops(kept):
        if len(rim) < 3 or not np.isin(rim, band).all():
            continue                            # an old hole, not one the cut made
        new_t.append(np.stack([np.roll(rim, -1), rim, np.full_like(rim, n)], axis=1))
        new_v.append(v[rim].mean(axis=0, keepdims=True))
        n += 1
    return np.concatenate(new_v), np.concatenate(new_t).astype(np.int64)


def remove_small_handles(vertices: np.ndarray, triangles: np.ndarray, *, max_loop_m: float,
                         max_handles: int = 32) -> tuple[np.ndarray, np.ndarray, int]:
    """Cut and cap the handles whose shortest loop is at most ``max_loop_m`` long.

    Returns
    -------
    vertices, triangles
        The mesh (unchanged if no handle was removed).
    removed : int
        Handles removed (the genus fell by this much).
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    stats = meshing.mesh_stats(v, t)
    if not stats.genus or not stats.edge_manifold or not stats.oriented:
        return v, t, 0
    removed = 0
    tried: set[tuple[int, ...]] = set()
    attempts = 4 * int(stats.genus) + 8       # each costs a topology pass over the whole mesh
    _, genus0, pieces0, loops0 = meshing.surface_topology(t)
    while removed < max_handles and genus0 and attempts > 0:
        change = None
        for piece in _candidate_pieces(v, t, max_loop_m / 2):
            if attempts <= 0:
                break
            found = _shortest_loop(v, t, piece)
            if found is None or found[1] > max_loop_m:
                continue
            loop, size = found
            signature = tuple(sorted(np.round(v[loop].mean(axis=0) / (max_loop_m / 4)).astype(int).tolist()))
            if signature in tried:
                continue
            tried.add(signature)
            attempts -= 1
            nv, nt = _cut_and_cap(v, t, loop)
            _, genus, pieces, loops = meshing.surface_topology(nt)
            if genus is not None and genus < genus0 and loops <= loops0 and pieces <= pieces0:
                log.info("topology: handle with a %.2f mm loop at %s removed (genus %d -> %d)", size * 1e3,
                         np.round(v[loop].mean(axis=0), 4).tolist(), genus0, genus)
                change = (nv, nt, genus, pieces, loops)
                break
        if change is None:
            break
        v, t, genus0, pieces0, loops0 = change
        removed += 1
    if removed:
        v, t = meshing.compact(v, t)
        t = meshing.orient_outward(v, t)
    return v, t, removed
