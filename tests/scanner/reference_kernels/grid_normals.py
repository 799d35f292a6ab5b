"""Today's (before issue 16) grid normals, in numpy."""

from __future__ import annotations

import numpy as np


def _differences(planes: list[np.ndarray], valid: np.ndarray, axis: int,
                 max_jump_ratio: float) -> tuple[list[np.ndarray], np.ndarray]:
    """Central (one-sided at gaps) differences of the coordinate planes along ``axis``, and where defined."""
    n = valid.shape[axis]
    lo = (slice(0, n - 1), slice(None)) if axis == 0 else (slice(None), slice(0, n - 1))
    hi = (slice(1, n), slice(None)) if axis == 0 else (slice(None), slice(1, n))
    z = planes[2]
    ok = valid[hi] & valid[lo] & (np.abs(z[hi] - z[lo]) <= max_jump_ratio * z[lo])
    okf = ok.astype(np.float32)
    count = np.zeros(valid.shape, np.float32)
    count[lo] += okf
    count[hi] += okf
    inv = 1.0 / np.maximum(count, 1.0)
    out = []
    for c in planes:
        step = (c[hi] - c[lo]) * okf
        d = np.zeros(valid.shape, np.float32)
        d[lo] += step
        d[hi] += step
        d *= inv
        out.append(d)
    return out, count > 0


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
    planes = [np.nan_to_num(np.ascontiguousarray(points[..., k], dtype=np.float32)) for k in range(3)]
    (xx, xy, xz), okx = _differences(planes, valid, 1, max_jump_ratio)
    (yx, yy, yz), oky = _differences(planes, valid, 0, max_jump_ratio)
    nx = xy * yz - xz * yy
    ny = xz * yx - xx * yz
    nz = xx * yy - xy * yx
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    px, py, pz = planes
    dist = np.sqrt(px * px + py * py + pz * pz)
    towards = -(nx * px + ny * py + nz * pz)          # n . (sensor - point), unnormalised
    defined = valid & okx & oky & (norm > 0) & (dist > 0)
    scale = np.where(defined, np.sign(towards) / np.where(defined, norm, 1.0), 0.0).astype(np.float32)
    normals = np.stack([nx * scale, ny * scale, nz * scale], axis=-1)
    incidence = np.where(defined, np.abs(towards) / np.where(defined, norm * dist, 1.0), 0.0).astype(np.float32)
    return normals, defined, incidence
