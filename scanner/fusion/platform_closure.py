"""Closing a turntable scan's open bottom on the platform plane.

A turntable camera cannot see the face an object stands on, nor the
downward-facing band just above it, so the fused surface ends in a rim a few
millimetres above the platform (two rims for a ring lying flat). The object is
known to rest on the platform (z = 0 in the turntable frame), so the physically
right closure is a vertical skirt from each bottom rim down to the platform
plane and a flat cap in that plane between them. The cap, a polygon that may
have holes, is triangulated with mapbox's earcut.
"""

from __future__ import annotations

import mapbox_earcut
import numpy as np
import open3d as o3d

from scanner.fusion.meshing import boundary_loops


def _signed_area(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _inside(point: np.ndarray, polygon: np.ndarray) -> bool:
    """Even-odd test of a 2D point against a polygon."""
    x, y = polygon[:, 0], polygon[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    crosses = (y > point[1]) != (yn > point[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = x + (point[1] - y) * (xn - x) / (yn - y)
    return bool(np.count_nonzero(crosses & (point[0] < xi)) % 2)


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
                      max_rim_height_m: float = 0.015,
                      min_free_fraction: float = 0.95) -> tuple[np.ndarray, np.ndarray, int]:
    """Close the scan's bottom rims with skirts down to the platform and a flat cap on it.

    A boundary loop is a bottom rim if it lies entirely below ``platform_z_m +
    max_rim_height_m`` and nothing of the mesh lies below it (so a skirt cannot
    cut through the surface). The rim enclosing the largest area seen from
    above is the cap's outline; rims inside it that wind the other way are its
    holes (the inner rim of a ring). Other holes are left to hole filling.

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
        Fraction of a rim's vertices from which a vertical ray down must meet no triangle.

    Returns
    -------
    vertices, triangles
        The mesh with the closure appended.
    closed : int
        Number of rims closed (0 if none).
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    rims = [lp for lp in boundary_loops(t)
            if len(lp) >= 3 and platform_z_m < v[lp, 2].min() and v[lp, 2].max() <= platform_z_m + max_rim_height_m]
    if not rims:
        return v, t, 0
    free = _free_below(v, t, v[np.concatenate(rims)])
    bounds = np.cumsum([0] + [len(lp) for lp in rims])
    rims = [lp for i, lp in enumerate(rims) if free[bounds[i]:bounds[i + 1]].mean() >= min_free_fraction]
    if not rims:
        return v, t, 0
    areas = [_signed_area(v[lp, :2]) for lp in rims]
    k = int(np.argmax(np.abs(areas)))
    outer, outer_area = rims[k], areas[k]
    holes = [lp for lp, a in zip(rims, areas)
             if lp is not outer and np.sign(a) != np.sign(outer_area) and _inside(v[lp[0], :2], v[outer, :2])]
    ring_loops = [outer] + holes

    new_v, new_t = [v], [t]
    n = len(v)
    skirt_ids = []
    for loop in ring_loops:
        m = len(loop)
        skirt = v[loop].copy()
        skirt[:, 2] = platform_z_m
        s = n + np.arange(m)
        nxt = np.roll(np.arange(m), -1)
        # Rim edge loop[i] -> loop[i+1] belongs to an existing triangle; the skirt runs against it.
        new_t.append(np.concatenate([np.stack([loop[nxt], loop, s], axis=1),
                                     np.stack([loop[nxt], s, s[nxt]], axis=1)]))
        new_v.append(skirt)
        skirt_ids.append(s)
        n += m
    ids = np.concatenate(skirt_ids)
    xy = np.concatenate(new_v[1:])[:, :2]
    ends = np.cumsum([len(s) for s in skirt_ids]).astype(np.uint32)
    cap = ids[mapbox_earcut.triangulate_float64(xy, ends).reshape(-1, 3).astype(np.int64)]
    # The skirts' lower edges run along their loops; the cap must wind against the outline.
    p = np.concatenate(new_v)[cap][:, :, :2]
    cross = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    flip = np.sign(cross) == np.sign(outer_area)
    cap[flip] = cap[flip][:, ::-1]
    new_t.append(cap)
    return np.concatenate(new_v), np.concatenate(new_t), len(ring_loops)
