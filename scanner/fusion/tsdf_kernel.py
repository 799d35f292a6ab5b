"""The compiled loops of TSDF integration: which blocks a view touches, and the per-voxel update.

Why numba: in numpy the update of one 1280x1024 view was a dozen passes over the
~800,000 voxels of its blocks (their coordinates from Open3D, a float64 transform
and projection, gathers, the running average), about 0.11 s, and the block search
a scipy dilation of a dense grid. Here each voxel is visited once: its centre is
computed as Open3D computes it (float32 ``index * voxel_m``), moved to the camera
frame and projected exactly as :meth:`calibration.camera_model.CameraModel.project`
does in float64 (:func:`scanner.geometry.projection.project_point`), and updated
with the same float32 running average (Curless & Levoy), so the volume is that of
the numpy version bit for bit. ``cache=True``: compiled once per machine.

Colour: with a ``colour_attr`` of four columns per voxel, each updated voxel
blends ``(r, g, b, 1)`` of its pixel's ``colours`` where the voxel is within the
truncation band and the colour is finite, else ``(0, 0, 0, 0)``, with the same
weights as the signed distance (the fourth column is the colour's weight
fraction, :meth:`scanner.fusion.tsdf.TsdfVolume.colour_at`); pass a
``colour_attr`` with zero columns for none.
"""

from __future__ import annotations

import numba
import numpy as np

from scanner.geometry.projection import project_point


@numba.njit(cache=True, nogil=True, error_model="numpy")
def usable_cells(points, valid, weights, tt_from_cam, cell_m):
    """Cells ``floor(p / cell_m)`` (int64) of the usable pixels' points moved to the turntable frame.

    Usable: valid with a positive weight; row-major order; the transform in float64, by columns.
    """
    h, w = valid.shape
    n = 0
    for y in range(h):
        for x in range(w):
            if valid[y, x] and weights[y, x] > 0:
                n += 1
    cells = np.empty((n, 3), np.int64)
    r = tt_from_cam
    i = 0
    for y in range(h):
        for x in range(w):
            if valid[y, x] and weights[y, x] > 0:
                px, py, pz = np.float64(points[y, x, 0]), np.float64(points[y, x, 1]), np.float64(points[y, x, 2])
                for k in range(3):
                    cells[i, k] = np.int64(np.floor((px * r[k, 0] + py * r[k, 1] + pz * r[k, 2] + r[k, 3]) / cell_m))
                i += 1
    return cells


@numba.njit(cache=True, nogil=True, error_model="numpy")
def mark_blocks(cells, reach, per_block, grid):
    """Mark in ``grid`` (blocks) every block holding a cell within ``reach`` cells of a point's cell.

    ``cells`` (N, 3) int64 are the points' cells, already shifted so that ``cells - reach``
    is not negative; a block is ``per_block`` cells along each axis.
    """
    last = (np.int64(-1), np.int64(-1), np.int64(-1))
    for i in range(cells.shape[0]):
        x0, y0, z0 = cells[i, 0], cells[i, 1], cells[i, 2]
        if (x0, y0, z0) == last:       # neighbouring pixels mostly share a cell
            continue
        last = (x0, y0, z0)
        for x in range((x0 - reach) // per_block, (x0 + reach) // per_block + 1):
            for y in range((y0 - reach) // per_block, (y0 + reach) // per_block + 1):
                for z in range((z0 - reach) // per_block, (z0 + reach) // per_block + 1):
                    grid[x, y, z] = True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def integrate_blocks(keys, buffers, b0, b1, resolution, voxel_m, cam_from_tt, camera, points, valid, weights,
                     truncation_m, max_weight, tsdf, weight, colours, colour_attr):
    """Update the voxels of blocks ``keys`` (stored at ``buffers``) from one view; returns how many.

    Parameters
    ----------
    keys : (B, 3) int32
        Block coordinates (blocks ``b0:b1`` are updated); voxel ``(i, j, k)`` of block ``b`` has its centre at
        ``(keys[b] * resolution + (i, j, k)) * voxel_m`` (float32, Open3D's convention)
        and is element ``buffers[b] * resolution**3 + i + resolution * (j + resolution * k)``.
    voxel_m : float32
    cam_from_tt : (4, 4) float64
        Camera from turntable frame.
    camera : float64 projection constants (:func:`scanner.geometry.projection.projection_constants`)
    points : (H, W, 3) float32
        The view's points (camera frame).
    valid : (H, W) bool
    weights : (H, W) array
        Per-pixel fusion weights; only valid pixels with a positive weight are used.
    truncation_m : float
    max_weight : float32
    tsdf, weight : float32 arrays, updated in place
    colours : (H, W, 3) float32; colour_attr : (voxels, 4 or 0) float32, updated in place
    """
    r00, r01, r02, r03 = cam_from_tt[0, 0], cam_from_tt[0, 1], cam_from_tt[0, 2], cam_from_tt[0, 3]
    r10, r11, r12, r13 = cam_from_tt[1, 0], cam_from_tt[1, 1], cam_from_tt[1, 2], cam_from_tt[1, 3]
    r20, r21, r22, r23 = cam_from_tt[2, 0], cam_from_tt[2, 1], cam_from_tt[2, 2], cam_from_tt[2, 3]
    h, w = valid.shape
    per_block = resolution * resolution * resolution
    coloured = colour_attr.shape[1] == 4
    count = 0
    # One row of a block (``resolution`` voxels along x) at a time: first the transform and the
    # projection of the whole row, straight-line code that the compiler vectorises, then the
    # lookups and updates.
    zs = np.empty(resolution, np.float64)
    us = np.empty(resolution, np.float64)
    vs = np.empty(resolution, np.float64)
    vx = np.empty(resolution, np.float64)
    for b in range(b0, b1):
        base = buffers[b] * per_block
        for i in range(resolution):
            vx[i] = np.float64(np.float32(keys[b, 0] * resolution + i) * voxel_m)
        for k in range(resolution):
            vz = np.float64(np.float32(keys[b, 2] * resolution + k) * voxel_m)
            for j in range(resolution):
                vy = np.float64(np.float32(keys[b, 1] * resolution + j) * voxel_m)
                for i in range(resolution):
                    z = vx[i] * r20 + vy * r21 + vz * r22 + r23
                    x = vx[i] * r00 + vy * r01 + vz * r02 + r03
                    y = vx[i] * r10 + vy * r11 + vz * r12 + r13
                    px, py = project_point(camera, x, y, z)
                    zs[i] = z
                    us[i] = np.rint(px)
                    vs[i] = np.rint(py)
                for i in range(resolution):
                    z, col, row = zs[i], us[i], vs[i]
                    if not (z > 0 and col >= 0 and col < w and row >= 0 and row < h):
                        continue
                    u, t = np.int64(col), np.int64(row)
                    if not (valid[t, u] and weights[t, u] > 0):
                        continue
                    c = np.float32(weights[t, u])
                    sdf = np.float64(points[t, u, 2]) - z
                    if not sdf >= -truncation_m:
                        continue
                    d = np.float32(min(sdf, truncation_m) / truncation_m)
                    v = base + i + resolution * (j + resolution * k)
                    w_old = weight[v]
                    w_new = w_old + c
                    tsdf[v] = (tsdf[v] * w_old + d * c) / w_new
                    if coloured:
                        r_, g_, b_ = colours[t, u, 0], colours[t, u, 1], colours[t, u, 2]
                        known = sdf <= truncation_m and np.isfinite(r_) and np.isfinite(g_) and np.isfinite(b_)
                        zero = np.float32(0.0)
                        row = (r_, g_, b_, np.float32(1.0)) if known else (zero, zero, zero, zero)
                        for ch in range(4):
                            colour_attr[v, ch] = (colour_attr[v, ch] * w_old + row[ch] * c) / w_new
                    weight[v] = min(w_new, max_weight)
                    count += 1
    return count
