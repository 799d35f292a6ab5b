"""Multi-pass turntable scans: passes of one object in different positions, registered to each other.

A single turntable pass cannot see the face the object stands on; a second
pass with the object laid on its side sees it. Each pass is reconstructed as
usual (its views refined against each other with the turntable prior, in its
own turntable frame); then every later pass is registered to the first:

1. **global**: each pass's registered views are merged into one cloud
   (voxel-downsampled, ~1% of the object) with FPFH features, and matched to
   the first pass's cloud by fast global registration and by RANSAC (both are
   tried; the alignment with the larger overlap after ICP wins, since one
   object seen twice can fool either matcher on a nearly symmetric shape);
2. **refined**: point-to-plane ICP of the whole pass at the refinement voxel,
   coarse to fine, symmetric objective with a Tukey kernel
   (:func:`scanner.registration.pairwise_icp.align_pair`).

A pass whose overlap stays below ``min_overlap`` is named and left out. The
views of all passes, in the first pass's frame, are then fused without any
closure on the platform: the underside is measured, not invented.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import open3d as o3d

from calibration import frames
from scanner.geometry.range_scan import RangeScan
from scanner.registration.global_registration import GlobalOptions, align_pair_globally, auto_voxel_m
from scanner.registration.pairwise_icp import align_pair, downsample_scan

log = logging.getLogger(__name__)
_reg = o3d.pipelines.registration


@dataclass(frozen=True)
class PassAlignment:
    """How pass ``index`` was placed in the first pass's frame."""

    index: int
    first_from_pass: np.ndarray
    overlap: float
    residual_m: float
    matcher: str
    accepted: bool

    def to_dict(self) -> dict:
        return {"pass": self.index, "overlap": round(self.overlap, 4), "residual_mm": round(self.residual_m * 1e3, 4),
                "matcher": self.matcher, "accepted": self.accepted,
                "first_from_pass": np.asarray(self.first_from_pass).round(9).tolist()}


def _pass_cloud(scans: Sequence[RangeScan], voxel_m: float):
    clouds = [downsample_scan(s, voxel_m=voxel_m) for s in scans]
    pcd = o3d.geometry.PointCloud()
    for c in clouds:
        pcd += c
    pcd = pcd.voxel_down_sample(voxel_m)
    n = np.asarray(pcd.normals)
    pcd.normals = o3d.utility.Vector3dVector(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12))
    return pcd


def register_passes(passes: Sequence[Sequence[RangeScan]], *, min_overlap: float = 0.3,
                    refine_voxel_m: float = 0.0015, max_distances_m: tuple[float, ...] = (0.006, 0.003, 0.0015)
                    ) -> tuple[list[list[RangeScan]], list[PassAlignment]]:
    """Each pass's views moved into the first pass's frame; passes that match nothing are left out.

    Returns the passes kept (the first unchanged) and one :class:`PassAlignment` per later pass.
    """
    if not passes:
        return [], []
    first = list(passes[0])
    voxel = auto_voxel_m(first)
    opt = GlobalOptions(voxel_m=voxel)
    fpfh = o3d.geometry.KDTreeSearchParamHybrid(radius=opt.feature_radius_factor * voxel, max_nn=100)
    target = _pass_cloud(first, voxel)
    target_f = _reg.compute_fpfh_feature(target, fpfh)
    target_fine = _pass_cloud(first, refine_voxel_m)
    out, report = [first], []
    for k, scans in enumerate(passes[1:], start=1):
        source = _pass_cloud(scans, voxel)
        source_f = _reg.compute_fpfh_feature(source, fpfh)
        best = None
        for matcher in ("fgr", "ransac"):
            t, overlap, residual = align_pair_globally(source, target, source_f, target_f, voxel_m=voxel,
                                                       options=replace(opt, matcher=matcher))
            log.info("passes: pass %d to pass 0 by %s: overlap %.2f, residual %.2f mm", k, matcher, overlap,
                     residual * 1e3)
            if best is None or overlap > best[1]:
                best = (t, overlap, residual, matcher)
        t, overlap, residual, matcher = best
        ok = overlap >= min_overlap
        if ok:
            fine = _pass_cloud(scans, refine_voxel_m).transform(t)
            a = align_pair(fine, target_fine, max_distances_m=max_distances_m, robust_kernel="tukey",
                           estimation="symmetric")
            t = a.transformation @ t
            log.info("passes: pass %d refined by %.3f deg / %.3f mm (fitness %.2f, rmse %.3f mm)", k,
                     frames.rotation_angle_deg(a.transformation[:3, :3]),
                     np.linalg.norm(a.transformation[:3, 3]) * 1e3, a.fitness, a.inlier_rmse_m * 1e3)
            out.append([s.with_pose(t @ s.turntable_from_camera) for s in scans])
        else:
            log.warning("passes: pass %d overlaps the first pass by only %.2f (< %.2f): left out", k, overlap,
                        min_overlap)
        report.append(PassAlignment(k, t, overlap, residual, matcher, ok))
    return out, report
