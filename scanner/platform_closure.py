"""Closing a turntable scan's open bottom on the platform plane.

A turntable camera cannot see the face an object stands on, nor the
downward-facing band just above it, so the fused surface ends in a rim a few
millimetres above the platform. The object is known to rest on the platform
(z = 0 in the turntable frame), so the physically right closure is a vertical
skirt from that rim down to the platform plane and a flat cap in that plane.
The cap is triangulated by ear clipping, so rims that are not star-shaped are
closed correctly too.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from scanner.meshing import boundary_loops


def _ear_clip(poly: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangles (indices into ``poly``, in the polygon's own winding) of a simple 2D polygon."""
    n = len(poly)
    area2 = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    sign = 1.0 if area2 >= 0 else -1.0
    idx = list(range(n))
    tris: list[tuple[int, int, int]] = []
    k = 0
    misses = 0
    while len(idx) > 3 and misses < len(idx):
        m = len(idx)
        a, b, c = idx[(k - 1) % m], idx[k % m], idx[(k + 1) % m]
        pa, pb, pc = poly[a], poly[b], poly[c]
        cross = (pb[0] - pa[0]) * (pc[1] - pa[1]) - (pb[1] - pa[1]) * (pc[0] - pa[0])
        is_ear = cross * sign > 0
        if is_ear:
            others = np.array([i for i in idx if i not in (a, b, c)])
            if len(others):
                q = poly[others]
                d1 = (pb[0] - pa[0]) * (q[:, 1] - pa[1]) - (pb[1] - pa[1]) * (q[:, 0] - pa[0])
                d2 = (pc[0] - pb[0]) * (q[:, 1] - pb[1]) - (pc[1] - pb[1]) * (q[:, 0] - pb[0])
                d3 = (pa[0] - pc[0]) * (q[:, 1] - pc[1]) - (pa[1] - pc[1]) * (q[:, 0] - pc[0])
                inside = (d1 * sign >= 0) & (d2 * sign >= 0) & (d3 * sign >= 0)
                is_ear = not inside.any()
        if is_ear:
            tris.append((a, b, c))
            idx.pop(k % m)
            k = max(k - 1, 0)
            misses = 0
        else:
            k += 1
            misses += 1
    if len(idx) == 3:
        tris.append((idx[0], idx[1], idx[2]))
    elif len(idx) > 3:  # degenerate polygon: close the rest with a fan
        tris.extend((idx[0], idx[i], idx[i + 1]) for i in range(1, len(idx) - 1))
    return tris


def _polygon_area(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))


def _free_below(vertices: np.ndarray, triangles: np.ndarray, points: np.ndarray) -> np.ndarray:
    """For each point, True if a vertical ray down from just below it meets no triangle."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)),
                        o3d.core.Tensor(triangles.astype(np.uint32)))
    rays = np.zeros((len(points), 6), np.float32)
    rays[:, :3] = points - [0.0, 0.0, 1e-4]
    rays[:, 5] = -1.0
    return ~np.isfinite(scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy())


def close_on_platform(vertices: np.ndarray, triangles: np.ndarray, *, platform_z_m: float = 0.0,
                      max_rim_height_m: float = 0.03,
                      min_free_fraction: float = 0.95) -> tuple[np.ndarray, np.ndarray, int]:
    """Close the scan's bottom rim with a skirt down to the platform and a flat cap on it.

    The bottom rim is the boundary loop enclosing the largest area seen from
    above. It is closed only if it lies entirely below ``platform_z_m +
    max_rim_height_m`` and nothing of the mesh lies below it (so the skirt
    cannot cut through the surface); other holes are left to hole filling.

    Parameters
    ----------
    vertices : (V, 3) array
        Turntable frame, metres.
    triangles : (T, 3) int array
        Consistently wound.
    platform_z_m : float
        Height of the platform surface.
    max_rim_height_m : float
        Highest rim that is closed on the platform.
    min_free_fraction : float
        Fraction of the rim's vertices from which a vertical ray down must meet no triangle.

    Returns
    -------
    vertices, triangles
        The mesh with the closure appended.
    closed : int
        1 if the bottom was closed, else 0.
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    loops = [lp for lp in boundary_loops(t) if len(lp) >= 3]
    if not loops:
        return v, t, 0
    loop = max(loops, key=lambda lp: _polygon_area(v[lp, :2]))
    rim = v[loop]
    if rim[:, 2].max() > platform_z_m + max_rim_height_m or rim[:, 2].min() <= platform_z_m:
        return v, t, 0
    if _free_below(v, t, rim).mean() < min_free_fraction:
        return v, t, 0
    n, m = len(v), len(loop)
    skirt = rim.copy()
    skirt[:, 2] = platform_z_m
    s = n + np.arange(m)
    nxt = np.roll(np.arange(m), -1)
    # Rim edge loop[i] -> loop[i+1] belongs to an existing triangle; the skirt runs against it.
    quads = np.concatenate([np.stack([loop[nxt], loop, s], axis=1),
                            np.stack([loop[nxt], s, s[nxt]], axis=1)])
    # The skirt's lower edges run s[i] -> s[i+1]; the cap's triangles run against them.
    cap = np.array([(s[c], s[b], s[a]) for a, b, c in _ear_clip(skirt[:, :2])], dtype=np.int64)
    return np.concatenate([v, skirt]), np.concatenate([t, quads, cap]), 1
