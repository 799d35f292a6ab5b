"""Pairwise ICP between two downsampled views, for :mod:`scanner.registration.multiview`.

Both clouds are in the turntable frame of their views' *initial* poses, so ICP
starts at the identity and estimates a small correction. open3d's legacy
(CPU) pipeline is used: it was measured 8-30x faster than the tensor one here.

Where the time went (the default demo's 16 views, 32 pairs, 14,000 points a view at
1.5 mm): three stages of 3-4, 3 and 2-3 iterations, each iteration a nearest-neighbour
search of every source point (about 8 ms with the k-d tree open3d builds for every
call), the stages costing about the same, and a fourth search to evaluate the result.
That evaluation is gone: open3d's own result is evaluated at the final transformation
(the poses are those of the separate evaluation to 2e-12 mm on the demo's views).

``coarse_voxel_m`` (off by default) runs the first ``coarse_stages`` stages on clouds
downsampled again to a coarser voxel (3 mm: a quarter of the points), which only bring
the later stages their start; the last stage, its distance, iterations and convergence
criteria are unchanged. It is off because each stage stops within its convergence
tolerance of its fixed point, so another start moves the result within that tolerance,
and the fused mesh does not forgive even that: a voxel whose projection lands on the
other side of a pixel boundary changes its distance, and a vertex near it moves by up to
a voxel. Measured on the pipeline benchmark's Gray-code session (16 views at 1280 px,
registration CPU time under load; the mesh against today's):

* the first stage coarse: 1.59 s of CPU instead of 1.99 s; poses within 1.2e-5 deg and
  0.05 um (at the working volume's corners) of today's; the mesh's 94,144 vertices the
  same to 0.015 um but for a few, which moved by up to 45 um;
* every stage but the last coarse: 1.08 s of CPU (and 2.1x less ICP time on its own);
  poses within 0.0004 deg and 2 um; the mesh within 0.05 um at the median, up to 0.19 mm
  where a cell flipped (4 more vertices); against the truth the same figures (median
  0.0280 mm, F-score 0.9919 against 0.9921, genus 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import open3d as o3d

from scanner.geometry.range_scan import RangeScan

_reg = o3d.pipelines.registration

RobustKernel = Literal["tukey", "huber", "none"]
Estimation = Literal["symmetric", "point_to_plane"]


@dataclass(frozen=True)
class PairwiseAlignment:
    """Result of :func:`align_pair`, evaluated at the last (finest) distance.

    Attributes
    ----------
    transformation : (4, 4) array
        ``target_from_source``: maps the source cloud onto the target cloud.
    fitness : float
        Fraction of source points with a target point within the last distance.
    inlier_rmse_m : float
        RMS point-to-point distance of those correspondences (open3d's measure).
    plane_rmse_m : float
        RMS distance of the same correspondences along the target normals.
    correspondences : int
    information : (6, 6) array
        Point-to-plane information of the alignment for *unit* residual variance,
        ``sum J^T J`` over the correspondences with ``J = [(q x n)^T, n^T]`` (``q``
        the target point, ``n`` its normal, both in the clouds' common frame): the
        curvature of the point-to-plane cost in a correction ``(omega, t)`` that moves
        points by ``omega x p + t``, i.e. about the frame's origin, in open3d's
        pose-graph order (rotation xyz, translation xyz). Divide by the residual
        variance for proper units. Unlike open3d's point-to-point
        ``get_information_matrix_from_point_clouds`` it knows that sliding along the
        surface is unconstrained (e.g. rotating a surface of revolution about its axis).
    centroid : (3,) array
        Mean of the corresponding target points (where the overlap is).
    """

    transformation: np.ndarray
    fitness: float
    inlier_rmse_m: float
    plane_rmse_m: float
    correspondences: int
    information: np.ndarray
    centroid: np.ndarray


def downsample_scan(scan: RangeScan, *, voxel_m: float) -> o3d.geometry.PointCloud:
    """The scan's valid points and normals, voxel-downsampled, in the turntable frame of its pose.

    Normals are averaged per voxel and re-normalised; if the scan has none
    (zero or non-finite), they are estimated by open3d and oriented to the sensor.
    The voxel grid is laid in the camera frame and only the remaining points are
    transformed (by open3d): a numpy (N, 3) @ (3, 3) product on 10^5-10^6 points
    was measured 10x slower than the rest of this function under CPU contention.
    """
    pts = scan.points[scan.valid].astype(np.float64)
    nrm = scan.normals[scan.valid].astype(np.float64)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    have_normals = len(nrm) > 0 and bool(np.isfinite(nrm).all()) and bool((np.abs(nrm).sum(axis=1) > 0).all())
    if have_normals:
        pcd.normals = o3d.utility.Vector3dVector(nrm)
    pcd = pcd.voxel_down_sample(voxel_m)
    if have_normals:
        n = np.asarray(pcd.normals)
        pcd.normals = o3d.utility.Vector3dVector(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12))
    elif len(pcd.points) > 0:
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * voxel_m, max_nn=30))
        pcd.orient_normals_towards_camera_location(np.zeros(3))
    return pcd.transform(np.asarray(scan.turntable_from_camera, dtype=float))


def coarse_cloud(cloud: o3d.geometry.PointCloud, *, voxel_m: float) -> o3d.geometry.PointCloud:
    """``cloud`` (with normals) downsampled again to ``voxel_m``, normals re-normalised (the coarse ICP stages)."""
    pcd = cloud.voxel_down_sample(voxel_m)
    if pcd.has_normals() and len(pcd.points) > 0:
        n = np.asarray(pcd.normals)
        pcd.normals = o3d.utility.Vector3dVector(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12))
    return pcd


def _estimation(estimation: Estimation, robust_kernel: RobustKernel,
                scale_m: float) -> _reg.TransformationEstimation:
    """The ICP objective with its robust kernel at ``scale_m``."""
    if robust_kernel == "tukey":
        kernel = _reg.TukeyLoss(k=scale_m)
    elif robust_kernel == "huber":
        kernel = _reg.HuberLoss(k=scale_m)
    else:
        kernel = _reg.L2Loss()
    if estimation == "symmetric":
        return _reg.TransformationEstimationSymmetric(kernel)
    return _reg.TransformationEstimationPointToPlane(kernel)


def align_pair(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, *,
               max_distances_m: tuple[float, ...], max_iterations: int = 30,
               robust_kernel: RobustKernel = "tukey",
               estimation: Estimation = "symmetric", coarse_voxel_m: float | None = None, coarse_stages: int = 1,
               coarse: tuple[o3d.geometry.PointCloud, o3d.geometry.PointCloud] | None = None) -> PairwiseAlignment:
    """Coarse-to-fine ICP of ``source`` onto ``target``, starting at the identity.

    Parameters
    ----------
    source, target : open3d.geometry.PointCloud
        Clouds with normals (both are used by the symmetric objective).
    max_distances_m : tuple of float
        Correspondence distance of each stage, decreasing; the robust kernel's
        scale follows it.
    max_iterations : int
        ICP iterations per stage.
    robust_kernel : {"tukey", "huber", "none"}
    estimation : {"symmetric", "point_to_plane"}
        Symmetric point-to-plane (Rusinkiewicz 2019, both normals) or classic
        point-to-plane (target normals).
    coarse_voxel_m : float, optional
        Run the first ``coarse_stages`` stages on the clouds downsampled to this voxel
        (:func:`coarse_cloud`); None: every stage on the clouds as given.
    coarse_stages : int
        How many stages, at most all but the last.
    coarse : (source, target) clouds, optional
        Those coarse clouds, computed before (e.g. once per view for all its pairs).

    Returns
    -------
    PairwiseAlignment
        All zeros (identity transformation) if either cloud is empty or
        nothing corresponds at the last distance.
    """
    t = np.eye(4)
    empty = PairwiseAlignment(t, 0.0, 0.0, 0.0, 0, np.zeros((6, 6)), np.zeros(3))
    if len(source.points) == 0 or len(target.points) == 0:
        return empty
    criteria = _reg.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=max_iterations)
    first = (source, target)
    n_coarse = min(coarse_stages, len(max_distances_m) - 1) if coarse_voxel_m is not None else 0
    if n_coarse > 0:
        first = coarse or (coarse_cloud(source, voxel_m=coarse_voxel_m), coarse_cloud(target, voxel_m=coarse_voxel_m))
        if len(first[0].points) == 0 or len(first[1].points) == 0:
            first = (source, target)
    for k, d in enumerate(max_distances_m):
        src, tgt = first if k < n_coarse else (source, target)
        res = _reg.registration_icp(src, tgt, d, t, _estimation(estimation, robust_kernel, d), criteria)
        t = np.asarray(res.transformation)
    # open3d's result is evaluated at its final transformation (the correspondences of the
    # source moved by each update in turn, which is the source moved by ``t`` to round-off).
    corr = np.asarray(res.correspondence_set)
    if len(corr) == 0:
        return PairwiseAlignment(t, 0.0, 0.0, 0.0, 0, np.zeros((6, 6)), np.zeros(3))
    p = np.asarray(source.points)[corr[:, 0]]
    p = np.einsum("ij,nj->ni", t[:3, :3], p) + t[:3, 3]
    q = np.asarray(target.points)[corr[:, 1]]
    n = np.asarray(target.normals)[corr[:, 1]]
    plane_rmse = float(np.sqrt(np.mean(np.einsum("ij,ij->i", p - q, n) ** 2)))
    jac = np.concatenate([np.cross(q, n), n], axis=1)
    info = jac.T @ jac
    return PairwiseAlignment(t, float(res.fitness), float(res.inlier_rmse), plane_rmse, len(corr),
                             0.5 * (info + info.T), q.mean(axis=0))
