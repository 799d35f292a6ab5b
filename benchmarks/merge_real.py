"""Merging real laser range scans without poses: Stanford's dragon (Cyberware 3030MS), ten of its fifteen views.

``.venv/bin/python benchmarks/merge_real.py [--views 0,24,72,...] [--voxel-mm 0.5]``

Runs :func:`scanner.merge.merge_scans.merge_scans` (global registration, refinement, TSDF) on the
range-grid PLYs of ``/work/shared/data/range_scans/dragon_stand/`` with *no* poses, then compares:

* **poses** against Stanford's ``.conf`` alignment (relative to the first scan: the gauge);
* **the mesh** against a reference: all 15 scans fused with the ``.conf`` poses as they are (no
  refinement; same fusion, same voxel), after a rigid alignment (point-to-plane ICP of the mesh's
  samples onto the reference, from the ``.conf`` pose of the first scan). The repository has no
  reconstruction of this scan set, so this is the stand-in for "the repository's own reconstruction"
  (``vs_reference``);
* the same against all 15 scans fused from the ``.conf`` poses *refined* by this project's multiway
  ICP and pose graph (``vs_reference_refined``): starting from the ``.conf``, the refinement moves the
  scans by up to 0.56 deg to the arrangement that the ten views without poses also reach (within
  0.003 deg), and every neighbouring pair then fits better than under the ``.conf``;
* each mesh also against the raw scan points of all 15 scans placed by that reference's poses.

The last stdout line is JSON (keys in ``benchmarks/README.md``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from calibration import frames
from scanner.demo.evaluation import distances_to_mesh, sample_surface
from scanner.io.range_grid import read_range_grid
from scanner.io.stanford_conf import read_conf
from scanner.merge.merge_scans import MergeOptions, merge_scans
from scanner.merge.register_and_fuse import ReconstructOptions
from scanner.merge.scan_inputs import load_scan

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "range_scans" / "dragon_stand"
ALL = [0, 24, 48, 72, 96, 120, 144, 168, 192, 216, 240, 264, 288, 312, 336]
TEN = [0, 24, 72, 96, 144, 168, 216, 240, 288, 312]


def _name(k: int) -> str:
    return f"dragonStandRight_{k}.ply"


def _compare(vertices, triangles, ref_v, ref_t, ref_points, threshold_m, samples=200_000):
    """Distances both ways, after a rigid ICP of the mesh onto the reference mesh."""
    ours = sample_surface(vertices, triangles, samples, seed=1)
    ref = sample_surface(ref_v, ref_t, samples, seed=2)
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(ours))
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(ref))
    tgt.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.002, max_nn=30))
    reg = o3d.pipelines.registration
    fit = np.eye(4)
    for d in (0.004, 0.002, 0.001):
        fit = np.asarray(reg.registration_icp(src, tgt, d, fit, reg.TransformationEstimationPointToPlane()).transformation)
    ours = frames.apply(fit, ours)
    v = frames.apply(fit, vertices)
    to_ref = distances_to_mesh(ours, ref_v, ref_t)
    to_ours = distances_to_mesh(ref, v, triangles)
    p, c = float(np.mean(to_ref <= threshold_m)), float(np.mean(to_ours <= threshold_m))
    raw_to_ours = distances_to_mesh(ref_points, v, triangles)
    ours_to_raw, _ = cKDTree(ref_points).query(ours)
    pr, cr = float(np.mean(ours_to_raw <= threshold_m)), float(np.mean(raw_to_ours <= threshold_m))
    return {
        "rigid_alignment_deg": frames.rotation_angle_deg(fit[:3, :3]),
        "rigid_alignment_mm": float(np.linalg.norm(fit[:3, 3]) * 1e3),
        "median_mm": float(np.median(to_ref) * 1e3), "p90_mm": float(np.percentile(to_ref, 90) * 1e3),
        "completeness_median_mm": float(np.median(to_ours) * 1e3),
        "precision": p, "completeness": c, "f_score": 2 * p * c / (p + c) if p + c else 0.0,
        "raw_points_median_mm": float(np.median(raw_to_ours) * 1e3),
        "raw_precision": pr, "raw_completeness": cr, "raw_f_score": 2 * pr * cr / (pr + cr) if pr + cr else 0.0,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", default=",".join(map(str, TEN)))
    ap.add_argument("--voxel-mm", type=float, default=0.5)
    ap.add_argument("--threshold-mm", type=float, default=1.25)
    ap.add_argument("--data", type=Path, default=DATA, help="the dragon_stand folder")
    args = ap.parse_args()
    data = args.data
    if not data.exists():
        print(json.dumps({"skipped": f"{data} not found"}))
        return 0
    views = [int(v) for v in args.views.split(",")]
    conf = read_conf(data / "dragonStandRight.conf")
    voxel = args.voxel_mm / 1000
    t = time.perf_counter()
    inputs = [load_scan(data / _name(k)) for k in views]
    load_s = time.perf_counter() - t
    result = merge_scans(inputs, options=MergeOptions(voxel_m=voxel))
    merge_s = time.perf_counter() - t - load_s
    print(f"merged {len(views)} views in {merge_s:.1f} s ({result.timings_s})", file=sys.stderr)

    first = _name(views[0])
    rot, trans = [], []
    for k in views:
        est = result.world_from_file[views.index(k)]
        if est is None:
            continue
        truth = frames.invert(conf[first]) @ conf[_name(k)]
        err = frames.invert(truth) @ est
        rot.append(frames.rotation_angle_deg(err[:3, :3]))
        trans.append(float(np.linalg.norm(err[:3, 3]) * 1e3))

    all_inputs = [load_scan(data / _name(k)) for k in ALL]
    # The references keep their handles (no topology pass): it changes no distance and takes minutes.
    fusion = ReconstructOptions(close_on_platform=False, registration=None, max_handle_loop_voxels=None)
    compared = {}
    ours_v = frames.apply(conf[first], result.mesh.vertices)   # ours: in the first scan's file frame
    for name, refine in (("vs_reference", False), ("vs_reference_refined", True)):
        reference = merge_scans(all_inputs, initial_poses=[conf[_name(k)] for k in ALL],
                                options=MergeOptions(voxel_m=voxel, refine=refine, fusion=fusion))
        placed = {n: p for n, p in zip(reference.names, reference.world_from_file)}
        raw = np.concatenate([frames.apply(placed[_name(k)], g.points[g.valid])
                              for k in ALL for g in [read_range_grid(data / _name(k))]])
        compared[name] = _compare(ours_v, result.mesh.triangles, reference.mesh.vertices, reference.mesh.triangles,
                                  raw, args.threshold_mm / 1000)
        print(f"{name}: {compared[name]}", file=sys.stderr)
    out = {
        "views": views, "left_out": result.left_out, "voxel_mm": args.voxel_mm,
        "threshold_mm": args.threshold_mm,
        "pose_rotation_error_deg": {"median": float(np.median(rot)), "max": float(np.max(rot))},
        "pose_translation_error_mm": {"median": float(np.median(trans)), "max": float(np.max(trans))},
        "global_pairs_tried": len(result.global_registration.pairs) if result.global_registration else 0,
        "global_pairs_accepted": sum(p.accepted for p in result.global_registration.pairs)
        if result.global_registration else 0,
        "mesh": {k: result.mesh.stats.to_dict()[k] for k in ("triangles", "watertight", "genus",
                                                              "euler_characteristic", "boundary_loops")},
        **compared,
        "load_s": load_s, "merge_s": merge_s, "timings_s": result.timings_s,
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
