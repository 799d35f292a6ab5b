"""Today's (before issue 16) TSDF integration, in numpy: the live volume with the old update."""

from __future__ import annotations

import numpy as np
import open3d as o3d
from scipy import ndimage

from calibration import frames
from calibration.errors import ScannerError
from scanner.fusion import tsdf as live
from scanner.geometry.range_scan import RangeScan

_BLOCK_RESOLUTION = live._BLOCK_RESOLUTION
_DENSE_GRID_LIMIT = live._DENSE_GRID_LIMIT


def _transform(a_from_b: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Rigid transform of (N, 3) points to float64, by columns.

    Same result as :func:`calibration.frames.apply`, but without a BLAS matrix
    product, whose threads make an (N, 3) x (3, 3) product several times slower
    than this on a busy machine.
    """
    p = [points[:, k].astype(np.float64) for k in range(3)]
    r, t = a_from_b[:3, :3], a_from_b[:3, 3]
    return np.stack([p[0] * r[i, 0] + p[1] * r[i, 1] + p[2] * r[i, 2] + t[i] for i in range(3)], axis=1)


class TsdfVolume(live.TsdfVolume):
    """:class:`scanner.fusion.tsdf.TsdfVolume` with the numpy integration."""

    def _blocks_near(self, points: np.ndarray) -> np.ndarray:
        """Block coordinates of every block meeting the truncation box of any point, (N, 3) int32.

        Points are marked in an occupancy grid of cells at most one truncation
        distance wide, the grid is dilated by the truncation distance (rounded
        up to whole cells, so the band is conservative), and the cells are
        merged into blocks. One scatter of the points plus a small dilation is
        several times cheaper than scattering every corner of every point's box.
        """
        per_block = max(1, int(np.ceil(self._block_m / self.truncation_m)))  # cells per block edge
        cell_m = self._block_m / per_block
        reach = int(np.ceil(self.truncation_m / cell_m))
        cells = np.floor(points / cell_m).astype(np.int64)
        lo = (cells.min(axis=0) - reach) // per_block * per_block  # grid starts on a block boundary
        cells -= lo
        dims = (cells.max(axis=0) + reach) // per_block * per_block + per_block
        if np.prod(dims) > _DENSE_GRID_LIMIT:  # a far outlier spread the box: sort-based instead
            near = np.unique(cells, axis=0)
            offsets = np.stack(np.meshgrid(*[np.arange(-reach, reach + 1)] * 3, indexing="ij"), -1)
            near = np.unique((near[:, None, :] + offsets.reshape(1, -1, 3)).reshape(-1, 3), axis=0)
            blocks = np.unique(near // per_block, axis=0)
        else:
            grid = np.zeros(tuple(dims), dtype=bool)
            grid[cells[:, 0], cells[:, 1], cells[:, 2]] = True
            grid = ndimage.binary_dilation(grid, structure=np.ones((3, 3, 3), dtype=bool),
                                           iterations=reach)
            b = dims // per_block
            grid = grid.reshape(b[0], per_block, b[1], per_block, b[2], per_block).any(axis=(1, 3, 5))
            blocks = np.argwhere(grid)
        return (blocks + lo // per_block).astype(np.int32)

    def integrate(self, scan: RangeScan) -> int:
        """Fuse one view, using its ``turntable_from_camera`` pose and per-pixel confidence.

        Parameters
        ----------
        scan : RangeScan
            Organised points in the camera frame, with ``valid`` and ``confidence``.

        Returns
        -------
        int
            Number of voxels updated.
        """
        usable = scan.valid & (scan.confidence > 0)
        if not usable.any():
            return 0
        world = _transform(scan.turntable_from_camera, scan.points[usable])
        coords = o3d.core.Tensor(self._blocks_near(world), device=self._device)
        hashmap = self._vbg.hashmap()
        new_buf, is_new = hashmap.activate(coords)
        buf, found = hashmap.find(coords)
        if not bool(found.numpy().all()):
            raise ScannerError("TSDF volume could not allocate its blocks; use a larger voxel_m "
                               "or crop the scans to the object")
        voxel_xyz, voxel_idx = self._vbg.voxel_coordinates_and_flattened_indices(buf)
        voxel_xyz = voxel_xyz.numpy()
        voxel_idx = voxel_idx.numpy().ravel()

        cam_from_tt = frames.invert(scan.turntable_from_camera)
        in_cam = _transform(cam_from_tt, voxel_xyz)
        z = in_cam[:, 2]
        ahead = z > 0
        in_cam, z, voxel_idx = in_cam[ahead], z[ahead], voxel_idx[ahead]
        pixels, _ = scan.camera.project(in_cam)
        col = np.rint(pixels[:, 0])
        row = np.rint(pixels[:, 1])
        h, w = scan.camera.shape
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        flat = row[inside].astype(np.int64) * w + col[inside].astype(np.int64)
        z, voxel_idx = z[inside], voxel_idx[inside]

        depth = scan.depth.ravel()[flat]
        conf = np.where(usable.ravel()[flat], scan.confidence.ravel()[flat], 0.0)
        sdf = depth - z
        update = (conf > 0) & (sdf >= -self.truncation_m)
        idx = voxel_idx[update]
        d = (np.minimum(sdf[update], self.truncation_m) / self.truncation_m).astype(np.float32)
        c = conf[update].astype(np.float32)

        # Weighted running average (Curless & Levoy eq. 3-4), weight capped.
        # The attribute arrays are fetched after activation: a rehash reallocates them.
        tsdf = self._vbg.attribute("tsdf").numpy().reshape(-1)
        weight = self._vbg.attribute("weight").numpy().reshape(-1)
        fresh = new_buf.numpy()[is_new.numpy()].astype(np.int64)  # recycled memory: clear it
        if fresh.size:
            fresh_voxels = (fresh[:, None] * _BLOCK_RESOLUTION**3 + np.arange(_BLOCK_RESOLUTION**3)).ravel()
            tsdf[fresh_voxels] = 0.0
            weight[fresh_voxels] = 0.0
        w_old = weight[idx]
        w_new = w_old + c
        tsdf[idx] = (tsdf[idx] * w_old + d * c) / w_new
        weight[idx] = np.minimum(w_new, self.max_weight)
        self.views_integrated += 1
        return int(idx.size)
