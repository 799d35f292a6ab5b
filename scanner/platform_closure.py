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


def close_on_platform(vertices: np.ndarray, triangles: np.ndarray, *, platform_z_m: float = 0.0,
                      max_rim_height_m: float = 0.03) -> tuple[np.ndarray, np.ndarray, int]:
    """Close boundary loops lying near the platform with a skirt and a flat cap on it.

    Parameters
    ----------
    vertices : (V, 3) array
        Turntable frame, metres.
    triangles : (T, 3) int array
        Consistently wound.
    platform_z_m : float
        Height of the platform surface.
    max_rim_height_m : float
        Only loops entirely below ``platform_z_m + max_rim_height_m`` are closed.

    Returns
    -------
    vertices, triangles
        The mesh with the closures appended.
    closed : int
        Number of loops closed.
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    new_v, new_t = [v], [t]
    n = len(v)
    closed = 0
    for loop in boundary_loops(t):
        rim = v[loop]
        if len(loop) < 3 or rim[:, 2].max() > platform_z_m + max_rim_height_m or rim[:, 2].min() < platform_z_m:
            continue
        m = len(loop)
        skirt = rim.copy()
        skirt[:, 2] = platform_z_m
        s = n + np.arange(m)
        nxt = np.roll(np.arange(m), -1)
        # Rim edge loop[i] -> loop[i+1] belongs to an existing triangle; the skirt runs against it.
        quads = np.concatenate([
            np.stack([loop[nxt], loop, s], axis=1),
            np.stack([loop[nxt], s, s[nxt]], axis=1)])
        # The skirt's lower edges run s[i] -> s[i+1]; the cap's triangles run against them.
        cap = np.array([(s[c], s[b], s[a]) for a, b, c in _ear_clip(skirt[:, :2])], dtype=np.int64)
        new_v.append(skirt)
        new_t.extend([quads, cap])
        n += m
        closed += 1
    return np.concatenate(new_v), np.concatenate(new_t), closed
