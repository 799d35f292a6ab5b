"""Screened Poisson surface reconstruction of posed range scans (Kazhdan & Hoppe 2013), via Open3D.

The scans' oriented points (turntable frame) are merged, voxel-downsampled
(normals averaged, so every region counts about the same however many scans
saw it) and handed to Open3D's ``create_from_point_cloud_poisson`` (Kazhdan's
PoissonRecon, screened). The octree depth is chosen so that its finest cell is
about one voxel. Poisson closes every hole with a smooth surface; where no
scan saw anything, that surface is invented, so vertices farther than
``trim_distance_factor`` voxels from every input point are removed (with
their triangles): what remains open there was not seen. Confidence enters as
a minimum: points with a confidence below ``min_confidence`` are left out
(Open3D's Poisson takes no per-point weights).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from calibration.errors import ScannerError
from scanner.fusion.meshing import compact
from scanner.geometry.range_scan import RangeScan


def poisson_mesh(scans: Sequence[RangeScan], *, voxel_m: float, min_confidence: float = 0.05,
                 trim_distance_factor: float = 2.0, weights: Sequence[np.ndarray] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Screened Poisson surface of the scans' posed points; (vertices, triangles) in the turntable frame.

    ``weights`` (per scan, (H, W)) replace the confidences for the ``min_confidence`` test.
    """
    pts, nrm = [], []
    for k, s in enumerate(scans):
        w = s.confidence if weights is None else weights[k]
        keep = s.valid & (w >= min_confidence)
        if not keep.any():
            continue
        sub = s.masked(keep)
        p, n, _ = sub.world_points()
        pts.append(p)
        nrm.append(n)
    if not pts:
        raise ScannerError("no confident points to reconstruct a surface from")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate(pts)))
    pcd.normals = o3d.utility.Vector3dVector(np.concatenate(nrm))
    pcd = pcd.voxel_down_sample(voxel_m)
    n = np.asarray(pcd.normals)
    pcd.normals = o3d.utility.Vector3dVector(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12))
    p = np.asarray(pcd.points)
    extent = float((p.max(axis=0) - p.min(axis=0)).max())
    depth = int(np.clip(np.ceil(np.log2(max(extent / voxel_m, 2.0))), 5, 12))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pcd, depth=depth, scale=1.1,
                                                                           linear_fit=False)
    v = np.asarray(mesh.vertices)
    t = np.asarray(mesh.triangles).astype(np.int64)
    d, _ = cKDTree(p).query(v, distance_upper_bound=trim_distance_factor * voxel_m)
    near = np.isfinite(d)
    return compact(v, t[near[t].all(axis=1)])
