"""Volumetric fusion of range scans into a truncated signed distance field (TSDF).

The method is Curless & Levoy (1996), "A volumetric method for building
complex models from range images": every voxel near a measured surface keeps
a weighted running average of its signed distance to the surface seen by each
view, and the fused surface is the zero level set, extracted by marching cubes.
Each pixel's weight is the scan's per-pixel ``confidence``, so uncertain
measurements move the average less than good ones.

Why the integration is written here rather than calling Open3D's
----------------------------------------------------------------
Open3D's ``VoxelBlockGrid.integrate`` takes a depth image and a pinhole
intrinsic matrix: it has no per-pixel weight (every pixel counts 1) and it
ignores lens distortion, which for a calibrated scanner camera would bend the
fused surface by up to several pixels' worth of depth at the image edges. (The
legacy ``ScalableTSDFVolume`` of Open3D 0.20 integrates nothing at all.) So we
use the ``VoxelBlockGrid`` only as sparse storage and for mesh extraction, and
do the projective update ourselves in numpy, following Open3D's own
"integrate_custom" example: voxel centres are moved into the camera frame and
projected with :meth:`CameraModel.project`, which applies the calibrated
distortion exactly, so no undistorted depth image is ever resampled.

The projective update is one compiled pass over the voxels of the view's
blocks (:func:`scanner.fusion.tsdf_kernel.integrate_blocks`), which tests each
voxel against the view's *depth window* (the depth of the usable pixels in their
bounding box, NaN elsewhere: one load instead of three), written by one pass over
the pixels that also finds the blocks near the view's points
(:func:`scanner.fusion.tsdf_kernel.view_pixels`, :func:`~scanner.fusion.tsdf_kernel.mark_blocks`);
both split their work between the kernel threads (:mod:`scanner.threads`). The
numpy version (about 0.11 s a 1280x1024 view) is kept as the reference of
``tests/scanner/test_kernels_reference.py``, which the compiled one matches bit
for bit. Open3D's ``VoxelBlockGrid`` keeps the storage: its hash map finds a view's
1,500 blocks in 0.3 ms and its attributes are numpy views without a copy, so a
block cache of our own would save nothing measurable (profile in the kernel module).

Signed distances are projective: ``sdf = depth(pixel) - z(voxel)`` along the
optical axis (positive in front of the surface, i.e. in free space), with the
depth of the nearest pixel. They are stored divided by the truncation distance,
in [-1, 1], as Open3D's extraction expects.

Colour (``colour=True``) is a four-channel attribute blended exactly as the
distance is, with the same weights: each updated voxel averages ``(r, g, b, 1)``
of its pixel's colour (``RangeScan.colour``) when the voxel lies within the
truncation band and the pixel has a colour, and ``(0, 0, 0, 0)`` otherwise. The
fourth channel is then the weighted share of the voxel's views that gave it a
colour, and ``rgb / share`` the weighted mean colour of those views alone
(pixels may have a distance and no colour, e.g. clipped in the white frame).
:meth:`TsdfVolume.colour_at` interpolates it trilinearly at the mesh's vertices.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import open3d as o3d

from calibration import frames
from calibration.errors import ScannerError
from scanner.fusion.meshing import canonical_order
from scanner.fusion.tsdf_kernel import integrate_blocks, mark_blocks, usable_rows, view_pixels
from scanner.geometry.projection import projection_constants
from scanner.geometry.range_scan import RangeScan
from scanner.threads import kernel_threads

_BLOCK_RESOLUTION = 8  # voxels per block edge (Open3D's usual value)
_DENSE_GRID_LIMIT = 50_000_000  # cells; above this the block set is found by np.unique
_NO_COLOUR = np.zeros((1, 1, 0), np.float32)
_NO_COLOUR_ATTR = np.zeros((1, 0), np.float32)
_POOL: dict[int, ThreadPoolExecutor] = {}


def _map(fn, items) -> list:
    """``fn`` over ``items``, in a pool of :func:`scanner.threads.kernel_threads` threads kept for the
    process (starting threads for every view cost about as much as a small view's update)."""
    items = list(items)
    threads = kernel_threads()
    if threads <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    pool = _POOL.get(threads)
    if pool is None:
        pool = _POOL.setdefault(threads, ThreadPoolExecutor(threads, thread_name_prefix="tsdf"))
    return list(pool.map(fn, items))


class TsdfVolume:
    """A sparse TSDF volume in the turntable frame, fused from range scans.

    Parameters
    ----------
    voxel_m : float
        Voxel edge length, metres.
    truncation_m : float, optional
        Truncation distance of the signed distance, metres. Default: 4 voxels.
        Should exceed the depth noise by a few standard deviations.
    max_weight : float
        Cap on a voxel's accumulated weight (sum of confidences), so that a long
        scan still lets later views correct the average (Curless & Levoy).
    block_count : int
        Initial number of 8x8x8-voxel blocks to reserve; the hash map grows as
        needed, at the cost of a rehash.
    colour : bool
        Also fuse the scans' colours (twice the memory of distances alone).

    Notes
    -----
    Voxel ``(i, j, k)`` has its centre at ``(i, j, k) * voxel_m`` in the
    turntable frame (Open3D's convention), so extracted vertices need no offset.
    """

    def __init__(self, *, voxel_m: float, truncation_m: float | None = None, max_weight: float = 100.0,
                 block_count: int = 20_000, colour: bool = False) -> None:
        if voxel_m <= 0:
            raise ValueError(f"voxel_m must be positive, got {voxel_m}")
        self.voxel_m = float(voxel_m)
        self.truncation_m = float(truncation_m) if truncation_m is not None else 4.0 * self.voxel_m
        if self.truncation_m <= 0:
            raise ValueError(f"truncation_m must be positive, got {truncation_m}")
        self.max_weight = float(max_weight)
        self._block_m = self.voxel_m * _BLOCK_RESOLUTION
        self._device = o3d.core.Device("CPU:0")
        self.colour = bool(colour)
        names, channels = ("tsdf", "weight"), (1, 1)
        if self.colour:     # not "color": Open3D would interpolate that one itself, as if it were plain RGB
            names, channels = names + ("colour",), channels + (4,)
        self._vbg = o3d.t.geometry.VoxelBlockGrid(
            attr_names=names, attr_dtypes=(o3d.core.float32,) * len(names),
            attr_channels=channels, voxel_size=self.voxel_m, block_resolution=_BLOCK_RESOLUTION,
            block_count=int(block_count), device=self._device)
        self.views_integrated = 0

    @property
    def block_count(self) -> int:
        """Number of allocated blocks."""
        return int(self._vbg.hashmap().size())

    def _cells(self) -> tuple[int, float, int]:
        """(cells per block edge, cell edge in metres, truncation distance in whole cells) of the block search.

        Cells are at most one truncation distance wide, so dilating by ``reach`` cells
        covers the truncation band conservatively.
        """
        per_block = max(1, int(np.ceil(self._block_m / self.truncation_m)))  # cells per block edge
        cell_m = self._block_m / per_block
        return per_block, cell_m, int(np.ceil(self.truncation_m / cell_m))

    def _view(self, scan: RangeScan, weights: np.ndarray):
        """The view's depth window and its usable pixels' cells (:func:`scanner.fusion.tsdf_kernel.view_pixels`).

        Returns ``(depth, r0, c0, cells, bounds)``, or None if no pixel is usable. The rows are
        split between the kernel threads at the median usable pixel.
        """
        h = scan.valid.shape[0]
        count, first, last = (np.empty(h, np.int64) for _ in range(3))
        halves = [0, h // 2, h] if kernel_threads() > 1 else [0, h]
        _map(lambda p: usable_rows(scan.valid, weights, halves[p], halves[p + 1], count, first, last),
             range(len(halves) - 1))
        rows = np.flatnonzero(count)
        if rows.size == 0:
            return None
        r0, r1 = int(rows[0]), int(rows[-1]) + 1
        c0, c1 = int(first.min()), int(last.max()) + 1
        offsets = np.concatenate([[0], np.cumsum(count)])
        n = int(offsets[-1])
        depth = np.empty((r1 - r0, c1 - c0), np.float32)
        cells = np.empty((n, 3), np.int64)
        _, cell_m, _ = self._cells()
        tt_from_cam = np.asarray(scan.turntable_from_camera, float)
        parts = kernel_threads() if n > 20_000 else 1
        cuts = [r0] + [int(np.searchsorted(offsets, n * p // parts)) for p in range(1, parts)] + [r1]
        bounds = [np.array([[np.iinfo(np.int64).max] * 3, [np.iinfo(np.int64).min] * 3]) for _ in range(parts)]

        def run(p: int) -> None:
            view_pixels(scan.points, scan.valid, weights, tt_from_cam, cell_m, r0, c0, cuts[p], cuts[p + 1],
                        int(offsets[cuts[p]]), depth, cells, bounds[p])

        _map(run, range(parts))
        both = np.stack(bounds)
        return depth, r0, c0, cells, np.stack([both[:, 0].min(axis=0), both[:, 1].max(axis=0)])

    def _blocks_near(self, cells: np.ndarray, bounds: np.ndarray) -> np.ndarray:
        """Block coordinates of every block meeting the truncation box of any usable point, (N, 3) int32.

        ``cells`` are the usable points' cells (:meth:`_cells`), ``bounds`` their least and largest
        per axis. They are marked in an occupancy grid, dilated by the truncation distance (rounded
        up to whole cells, so the band is conservative), and merged into blocks; the blocks come
        in lexicographic order.
        """
        per_block, _, reach = self._cells()
        lo = (bounds[0] - reach) // per_block * per_block
        cells -= lo                     # the grid starts on a block boundary
        dims = (bounds[1] - lo + reach) // per_block * per_block + per_block
        if np.prod(dims) > _DENSE_GRID_LIMIT:  # a far outlier spread the box: sort-based instead
            near = np.unique(cells, axis=0)
            offsets = np.stack(np.meshgrid(*[np.arange(-reach, reach + 1)] * 3, indexing="ij"), -1)
            near = np.unique((near[:, None, :] + offsets.reshape(1, -1, 3)).reshape(-1, 3), axis=0)
            blocks = np.unique(near // per_block, axis=0)
        else:
            grid = np.zeros(tuple(dims // per_block), dtype=bool)
            mark_blocks(cells, reach, per_block, grid)
            blocks = np.argwhere(grid)
        return (blocks + lo // per_block).astype(np.int32)

    def integrate(self, scan: RangeScan, weights: np.ndarray | None = None) -> int:
        """Fuse one view, using its ``turntable_from_camera`` pose and per-pixel weights.

        Parameters
        ----------
        scan : RangeScan
            Organised points in the camera frame, with ``valid`` and ``confidence``.
        weights : (H, W) array, optional
            Per-pixel weight of each measurement (:func:`scanner.fusion.weights.fusion_weights`);
            default the scan's ``confidence``.

        Returns
        -------
        int
            Number of voxels updated.
        """
        weights = scan.confidence if weights is None else np.asarray(weights, dtype=np.float32)
        if weights.shape != scan.valid.shape:
            raise ValueError(f"weights have shape {weights.shape}, expected {scan.valid.shape}")
        view = self._view(scan, weights)
        if view is None:
            return 0
        depth, r0, c0, cells, bounds = view
        keys = self._blocks_near(cells, bounds)
        coords = o3d.core.Tensor(keys, device=self._device)
        hashmap = self._vbg.hashmap()
        new_buf, is_new = hashmap.activate(coords)
        buf, found = hashmap.find(coords)
        if not bool(found.numpy().all()):
            raise ScannerError("TSDF volume could not allocate its blocks; use a larger voxel_m "
                               "or crop the scans to the object")
        # The attribute arrays are fetched after activation: a rehash reallocates them.
        tsdf = self._vbg.attribute("tsdf").numpy().reshape(-1)
        weight = self._vbg.attribute("weight").numpy().reshape(-1)
        fresh = new_buf.numpy()[is_new.numpy()].astype(np.int64)  # recycled memory: clear it, block by block
        if fresh.size:
            tsdf.reshape(-1, _BLOCK_RESOLUTION**3)[fresh] = 0.0
            weight.reshape(-1, _BLOCK_RESOLUTION**3)[fresh] = 0.0
        buffers = buf.numpy().astype(np.int64).ravel()
        colours, colour_attr = _NO_COLOUR, _NO_COLOUR_ATTR
        if self.colour:
            colour_attr = self._vbg.attribute("colour").numpy().reshape(-1, 4)
            if fresh.size:
                colour_attr.reshape(-1, _BLOCK_RESOLUTION**3, 4)[fresh] = 0.0
            h, w = scan.valid.shape
            colours = (np.full((h, w, 3), np.nan, np.float32) if scan.colour is None
                       else np.ascontiguousarray(scan.colour, np.float32))
        args = (_BLOCK_RESOLUTION, np.float32(self.voxel_m), frames.invert(scan.turntable_from_camera),
                projection_constants(scan.camera, np.float64), depth, r0, c0, weights, self.truncation_m,
                np.float32(self.max_weight), tsdf, weight, colours, colour_attr)
        # Blocks are independent: the kernel threads take a share each (the kernel releases the GIL).
        parts = kernel_threads() if len(keys) > 64 else 1
        cuts = [len(keys) * p // parts for p in range(parts + 1)]
        counts = _map(lambda p: integrate_blocks(keys, buffers, cuts[p], cuts[p + 1], *args), range(parts))
        self.views_integrated += 1
        return int(sum(counts))

    def colour_at(self, points: np.ndarray) -> np.ndarray:
        """Fused colour at turntable-frame ``points`` (N, 3), trilinear over the voxels that have one.

        Returns (N, 3) float64, NaN where no neighbouring voxel has a colour (or without ``colour=True``).
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3) / self.voxel_m
        out = np.full((len(p), 3), np.nan)
        if not self.colour or len(p) == 0 or self.block_count == 0:
            return out
        colour = self._vbg.attribute("colour").numpy().reshape(-1, 4)
        base = np.floor(p).astype(np.int64)
        frac = p - base
        total = np.zeros((len(p), 4))
        hashmap = self._vbg.hashmap()
        for corner in np.ndindex(2, 2, 2):
            voxel = base + corner
            block = np.floor_divide(voxel, _BLOCK_RESOLUTION)
            local = voxel - block * _BLOCK_RESOLUTION
            buf, found = hashmap.find(o3d.core.Tensor(block.astype(np.int32), device=self._device))
            found = found.numpy().astype(bool)
            flat = (buf.numpy().astype(np.int64) * _BLOCK_RESOLUTION**3 + local[:, 0]
                    + _BLOCK_RESOLUTION * local[:, 1] + _BLOCK_RESOLUTION**2 * local[:, 2])
            flat = np.where(found, flat, 0)
            tri = np.prod(np.where(np.array(corner) == 1, frac, 1.0 - frac), axis=1)
            total += np.where(found, tri, 0.0)[:, None] * colour[flat]
        have = total[:, 3] > 1e-4        # some weight of coloured views nearby
        out[have] = total[have, :3] / total[have, 3:]
        return out

    def extract_mesh(self, *, weight_threshold: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
        """Marching-cubes mesh of the zero level set.

        Parameters
        ----------
        weight_threshold : float
            Minimum accumulated weight (sum of confidences) for a voxel to be used;
            e.g. 0.5 needs one good view or a few poor ones.

        Returns
        -------
        vertices : (V, 3) float64
            Turntable frame, metres.
        triangles : (T, 3) int64
        """
        empty = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        if self.block_count == 0:
            return empty
        active = self._vbg.hashmap().active_buf_indices().numpy().astype(np.int64)
        weight = self._vbg.attribute("weight").numpy().reshape(-1, _BLOCK_RESOLUTION**3)[active]
        if not (weight >= weight_threshold).any():
            return empty    # Open3D 0.20 fails on a volume with nothing to mesh instead of returning nothing
        try:
            mesh = self._vbg.extract_triangle_mesh(weight_threshold=float(weight_threshold))
        except RuntimeError as e:
            if "has shape {0}" not in str(e):
                raise
            return empty    # weights, but no zero crossing: Open3D 0.20 fails the same way
        if "positions" not in mesh.vertex or mesh.vertex.positions.shape[0] == 0:
            return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        vertices = mesh.vertex.positions.numpy().astype(np.float64)
        triangles = mesh.triangle.indices.numpy().astype(np.int64)
        return canonical_order(vertices, triangles)
