"""Normals of organised point grids (range images), from any range source.

Central differences between grid neighbours, skipping depth discontinuities
(one-sided next to a gap), crossed into a normal oriented towards the sensor.

Why numba: written with arrays, every pixel's normal took some twenty passes over
million-point planes (differences, counts, the cross product, norms, signs), about
0.13 s a 1280x1024 view. One compiled pass per pixel (``cache=True``: compiled once
per machine) reads each neighbour once. It keeps the float32 arithmetic of the
array version operation for operation, so the normals are the same bit for bit
(``tests/scanner/test_kernels_reference.py`` compares them).
"""

from __future__ import annotations

import numba
import numpy as np

_F32_MAX = np.float32(np.finfo(np.float32).max)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _finite(v):
    """``np.nan_to_num`` of one float32."""
    if np.isnan(v):
        return np.float32(0.0)
    if v > _F32_MAX:
        return _F32_MAX
    if v < -_F32_MAX:
        return -_F32_MAX
    return v


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _linked(points, valid, y0, x0, y1, x1, jump):
    """Whether neighbours 0 and 1 are both valid and not across a depth discontinuity."""
    z0 = _finite(points[y0, x0, 2])
    return valid[y0, x0] and valid[y1, x1] and abs(_finite(points[y1, x1, 2]) - z0) <= jump * z0


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _derivative(points, valid, y, x, dy, dx, jump):
    """Mean of the defined differences to the next and from the previous pixel along (dy, dx), per
    coordinate, and whether one is defined."""
    h, w = valid.shape
    nxt = y + dy < h and x + dx < w and _linked(points, valid, y, x, y + dy, x + dx, jump)
    prv = y - dy >= 0 and x - dx >= 0 and _linked(points, valid, y - dy, x - dx, y, x, jump)
    count = np.float32(0.0)
    if nxt:
        count = count + np.float32(1.0)
    if prv:
        count = count + np.float32(1.0)
    inv = np.float32(1.0) / max(count, np.float32(1.0))
    # The same additions in the same order as the array version: the step to the next pixel
    # first, then the step from the previous one.
    return (_mean_step(points, y, x, dy, dx, 0, nxt, prv, inv), _mean_step(points, y, x, dy, dx, 1, nxt, prv, inv),
            _mean_step(points, y, x, dy, dx, 2, nxt, prv, inv), count > 0)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _mean_step(points, y, x, dy, dx, k, nxt, prv, inv):
    total = np.float32(0.0)
    if nxt:
        total = total + (_finite(points[y + dy, x + dx, k]) - _finite(points[y, x, k]))
    if prv:
        total = total + (_finite(points[y, x, k]) - _finite(points[y - dy, x - dx, k]))
    return total * inv


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _grid_normals(points, valid, jump, normals, defined, incidence):
    h, w = valid.shape
    for y in range(h):
        for x in range(w):
            normals[y, x, 0] = 0.0
            normals[y, x, 1] = 0.0
            normals[y, x, 2] = 0.0
            defined[y, x] = False
            incidence[y, x] = 0.0
            if not valid[y, x]:
                continue
            xx, xy, xz, okx = _derivative(points, valid, y, x, 0, 1, jump)
            yx, yy, yz, oky = _derivative(points, valid, y, x, 1, 0, jump)
            nx = xy * yz - xz * yy
            ny = xz * yx - xx * yz
            nz = xx * yy - xy * yx
            norm = np.sqrt(nx * nx + ny * ny + nz * nz)
            px = _finite(points[y, x, 0])
            py = _finite(points[y, x, 1])
            pz = _finite(points[y, x, 2])
            dist = np.sqrt(px * px + py * py + pz * pz)
            towards = -(nx * px + ny * py + nz * pz)          # n . (sensor - point), unnormalised
            if not (okx and oky and norm > 0 and dist > 0):
                continue
            sign = np.float32(1.0) if towards > 0 else (np.float32(-1.0) if towards < 0 else np.float32(0.0))
            scale = sign / norm
            normals[y, x, 0] = nx * scale
            normals[y, x, 1] = ny * scale
            normals[y, x, 2] = nz * scale
            defined[y, x] = True
            incidence[y, x] = abs(towards) / (norm * dist)


def grid_normals(points: np.ndarray, valid: np.ndarray, *,
                 max_jump_ratio: float = 0.02) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normals of an organised point grid, oriented towards the sensor at the origin.

    Parameters
    ----------
    points : (H, W, 3) array
        Points in the sensor frame (NaN or anything where not ``valid``).
    valid : (H, W) bool
    max_jump_ratio : float
        Neighbours whose depth differs by more than this times the depth are
        across a discontinuity and not used.

    Returns
    -------
    normals : (H, W, 3) float32
        Zero where undefined.
    defined : (H, W) bool
        Valid pixels with a usable neighbour along both grid axes.
    incidence : (H, W) float32
        Cosine between the normal and the direction to the sensor (0 where undefined).
    """
    pts = np.ascontiguousarray(points, dtype=np.float32)
    ok = np.ascontiguousarray(valid, dtype=bool)
    h, w = ok.shape
    normals = np.empty((h, w, 3), np.float32)
    defined = np.empty((h, w), bool)
    incidence = np.empty((h, w), np.float32)
    _grid_normals(pts, ok, np.float32(max_jump_ratio), normals, defined, incidence)
    return normals, defined, incidence
