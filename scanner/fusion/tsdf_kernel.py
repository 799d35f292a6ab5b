"""The compiled loops of TSDF integration: the view's usable pixels, which blocks it touches, the per-voxel update.

Why numba: in numpy the update of one 1280x1024 view was a dozen passes over the
~800,000 voxels of its blocks (their coordinates from Open3D, a float64 transform
and projection, gathers, the running average), about 0.11 s, and the block search
a scipy dilation of a dense grid. Here each voxel is visited once: its centre is
computed as Open3D computes it (float32 ``index * voxel_m``), moved to the camera
frame and projected exactly as :meth:`calibration.camera_model.CameraModel.project`
does in float64 (:func:`scanner.geometry.projection.project_point`), and updated
with the same float32 running average (Curless & Levoy), so the volume is that of
the numpy version bit for bit. ``cache=True``: compiled once per machine.

Where the time went, and the layout that follows (profiled on the default demo's
views, 1,500 blocks = 770,000 voxels a view, of which 300,000 are updated): the
projection of a row of 8 voxels compiles to AVX-512 code and costs 1.4 ms a view;
testing each voxel's pixel cost 4-5 ms more, as three scattered loads (``valid``,
``weights``, ``points[..., 2]``: three arrays, 17 bytes a pixel) and unpredictable
branches. So :func:`view_pixels` first writes the view's *depth window*: the depth
(float32, exactly ``points[..., 2]``) of each usable pixel (valid, positive weight)
inside the bounding box of the usable pixels, NaN elsewhere; one float32 load then
answers "usable and in the truncation band" (``depth - z >= -truncation``, false for
NaN) without a branch, and the loop vectorises with gathers. Only the voxels that
pass load their weight (and colour). The same pass finds the usable pixels' cells
for the block search (:func:`mark_blocks`), so the image is read once. Measured on one
thread (CPU time, 16 views): the update 7.3 -> 5.8 ms a view, of which the row's test is
now 2.5-3.4 ms and the updates of the voxels that passed the rest (scalar: with its
stores the loop would not vectorise, and branch-free selects were no faster); the block
search 3 -> 2.3 ms (the pixels read once, the window written in the same pass).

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
def usable_rows(valid, weights, y0, y1, count, first, last):
    """Rows ``y0:y1`` of the image: the number of usable pixels (valid, weight > 0), the first and last usable column.

    Written to ``count``, ``first``, ``last`` ((H,) int64); a row with none gets ``first = W``, ``last = -1``.
    """
    w = valid.shape[1]
    for y in range(y0, y1):
        n, lo, hi = 0, w, -1
        for x in range(w):       # branch-free: vectorised
            u = valid[y, x] & (weights[y, x] > 0)
            n += np.int64(u)
            lo = min(lo, x if u else w)
            hi = max(hi, x if u else -1)
        count[y], first[y], last[y] = n, lo, hi


@numba.njit(cache=True, nogil=True, error_model="numpy")
def view_pixels(points, valid, weights, tt_from_cam, cell_m, r0, c0, y0, y1, offset, depth, cells, bounds):
    """Rows ``y0:y1`` of the depth window and the cells of their usable pixels.

    ``depth`` (the window: image rows ``r0:``, columns ``c0:``) gets each usable
    pixel's depth ``points[y, x, 2]`` and NaN elsewhere; ``cells[offset:]`` gets the
    cells ``floor(p / cell_m)`` of the usable pixels' points moved to the turntable
    frame (float64, by columns), in row-major order; ``bounds`` (2, 3) the least and
    largest cell along each axis (unchanged if there is none).
    """
    hd, wd = depth.shape
    r = tt_from_cam
    i = offset
    nan = np.float32(np.nan)
    for y in range(y0, y1):
        for x in range(c0, c0 + wd):
            if valid[y, x] and weights[y, x] > 0:
                depth[y - r0, x - c0] = points[y, x, 2]
                px, py, pz = np.float64(points[y, x, 0]), np.float64(points[y, x, 1]), np.float64(points[y, x, 2])
                for k in range(3):
                    c = np.int64(np.floor((px * r[k, 0] + py * r[k, 1] + pz * r[k, 2] + r[k, 3]) / cell_m))
                    cells[i, k] = c
                    bounds[0, k] = min(bounds[0, k], c)
                    bounds[1, k] = max(bounds[1, k], c)
                i += 1
            else:
                depth[y - r0, x - c0] = nan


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
def integrate_blocks(keys, buffers, b0, b1, resolution, voxel_m, cam_from_tt, camera, depth, r0, c0, weights,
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
    depth : (Hd, Wd) float32
        The view's depth window (:func:`view_pixels`): image rows ``r0:``, columns ``c0:``; NaN where
        the pixel is not usable (invalid, or a weight that is not positive).
    weights : (H, W) array
        Per-pixel fusion weights (of the whole image).
    truncation_m : float
    max_weight : float32
    tsdf, weight : float32 arrays, updated in place
    colours : (H, W, 3) float32; colour_attr : (voxels, 4 or 0) float32, updated in place

    Notes
    -----
    A voxel is updated where its pixel (the nearest to its projection) is usable and
    ``depth - z >= -truncation_m``: the test of the numpy version, whose ``valid``,
    ``weights > 0`` and finite-depth checks the depth window's NaN holds in one load.
    """
    r00, r01, r02, r03 = cam_from_tt[0, 0], cam_from_tt[0, 1], cam_from_tt[0, 2], cam_from_tt[0, 3]
    r10, r11, r12, r13 = cam_from_tt[1, 0], cam_from_tt[1, 1], cam_from_tt[1, 2], cam_from_tt[1, 3]
    r20, r21, r22, r23 = cam_from_tt[2, 0], cam_from_tt[2, 1], cam_from_tt[2, 2], cam_from_tt[2, 3]
    hd, wd = depth.shape
    flat = depth.ravel()
    col_lo, col_hi, row_lo, row_hi = np.float64(c0), np.float64(c0 + wd), np.float64(r0), np.float64(r0 + hd)
    per_block = resolution * resolution * resolution
    wdf = np.float64(wd)      # the window's index in float64: exact, and it lets the test vectorise
    coloured = colour_attr.shape[1] == 4
    count = 0
    # One row of a block (``resolution`` voxels along x, at most 64) at a time: the transform and the
    # projection of the whole row, then its depth test (one gather), each straight-line code that the
    # compiler vectorises (the test as a reduction to a bit mask: stores to a per-row array kept it
    # scalar); then the updates of the voxels that passed.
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
                mask = np.uint64(0)
                for i in range(resolution):
                    z, col, row = zs[i], us[i], vs[i]
                    inside = (z > 0) & (col >= col_lo) & (col < col_hi) & (row >= row_lo) & (row < row_hi)
                    f = np.uint64((row - row_lo) * wdf + (col - col_lo)) if inside else np.uint64(0)
                    passed = inside & (np.float64(flat[f]) - z >= -truncation_m)
                    mask |= np.uint64(passed) << np.uint64(i)
                if mask == 0:
                    continue
                for i in range(resolution):
                    if not (mask >> np.uint64(i)) & np.uint64(1):
                        continue
                    u, t = np.int64(us[i]), np.int64(vs[i])
                    sdf = np.float64(flat[(t - r0) * wd + (u - c0)]) - zs[i]
                    c = np.float32(weights[t, u])
                    d = np.float32(min(sdf, truncation_m) / truncation_m)
                    v = base + i + resolution * (j + resolution * k)
                    w_old = weight[v]
                    w_new = w_old + c
                    tsdf[v] = (tsdf[v] * w_old + d * c) / w_new
                    if coloured:
                        r_, g_, b_ = colours[t, u, 0], colours[t, u, 1], colours[t, u, 2]
                        known = sdf <= truncation_m and np.isfinite(r_) and np.isfinite(g_) and np.isfinite(b_)
                        zero = np.float32(0.0)
                        rgba = (r_, g_, b_, np.float32(1.0)) if known else (zero, zero, zero, zero)
                        for ch in range(4):
                            colour_attr[v, ch] = (colour_attr[v, ch] * w_old + rgba[ch] * c) / w_new
                    weight[v] = min(w_new, max_weight)
                    count += 1
    return count
