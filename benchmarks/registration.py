"""Registration of range scans without poses: accuracy against known poses, and time, for 10 to 50 scans.

``.venv/bin/python benchmarks/registration.py [--scans 10,20,50] [--noise-mm 0.05] [--size 200x160]``

Each scan is a ray-cast view (a pinhole camera, 28 degree field of view, 0.45 m away, looking at the
object's centre from a random direction between 30 degrees below and 60 degrees above the horizon)
of a bumpy closed blob about 0.15 m across (no symmetry), with Gaussian noise on every point. The
scans are given *no* poses: each is in its own camera frame. Then

* ``global``: :func:`scanner.registration.global_registration.register_globally` (FPFH, fast global
  registration on every candidate pair, overlap check, spanning tree);
* ``refined``: :func:`scanner.registration.multiview.register_views` with ``graph="overlap"``
  (multiway symmetric ICP and a pose graph with a line process).

Errors are of each scan's pose relative to scan 0 (the gauge), against the ray-caster's poses.
The last stdout line is JSON (keys in ``benchmarks/README.md``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import open3d as o3d

from calibration import frames
from calibration.camera_model import CameraModel
from scanner.geometry.range_scan import RangeScan
from scanner.registration.global_registration import GlobalOptions, register_globally
from scanner.registration.multiview import RegistrationOptions, register_views


def blob() -> o3d.geometry.TriangleMesh:
    mesh = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=80)
    v = np.asarray(mesh.vertices)
    th, ph = np.arctan2(v[:, 1], v[:, 0]), np.arccos(np.clip(v[:, 2], -1, 1))
    r = 0.06 * (1 + 0.12 * np.sin(3 * th + 0.4) * np.sin(2 * ph) + 0.08 * np.cos(5 * th) * np.sin(ph) ** 2
                + 0.06 * np.cos(3 * ph) + 0.05 * np.sin(7 * th + 2 * ph))
    mesh.vertices = o3d.utility.Vector3dVector(v * r[:, None] * np.array([1.0, 0.8, 1.1]))
    return mesh


def views(n: int, *, noise_m: float, size: tuple[int, int], seed: int) -> tuple[list[RangeScan], list[np.ndarray]]:
    cam = CameraModel.from_fov(*size, hfov_deg=28.0)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(blob()))
    rays = cam.pixel_rays().astype(np.float64)
    rng = np.random.default_rng(seed)
    scans, poses = [], []
    for _ in range(n):
        az, el = rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(-30, 60))
        eye = 0.45 * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        pose = frames.look_at(eye, np.zeros(3))                      # world_from_camera
        d = frames.rotate(pose, rays)
        hit = scene.cast_rays(o3d.core.Tensor(np.concatenate([np.broadcast_to(eye, d.shape), d], -1)
                                              .astype(np.float32)))
        t = hit["t_hit"].numpy()
        valid = np.isfinite(t)
        pts = (rays * t[..., None]).astype(np.float32)
        pts[valid] += rng.normal(0, noise_m, (int(valid.sum()), 3)).astype(np.float32)
        nrm = frames.rotate(frames.invert(pose), hit["primitive_normals"].numpy().astype(np.float64))
        nrm *= -np.sign(np.einsum("...i,...i->...", nrm, pts))[..., None]
        pts[~valid] = np.nan
        nrm[~valid] = 0
        scans.append(RangeScan(pts, valid, valid.astype(np.float32), nrm.astype(np.float32), cam))
        poses.append(pose)
    return scans, poses


def errors(est: list, truth: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    rot, trans = [], []
    for p, t in zip(est, truth):
        if p is None:
            continue
        e = frames.invert(frames.invert(truth[0]) @ t) @ (frames.invert(est[0]) @ p)
        rot.append(frames.rotation_angle_deg(e[:3, :3]))
        trans.append(float(np.linalg.norm(e[:3, 3])))
    return np.array(rot), np.array(trans)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", default="10,20,50")
    ap.add_argument("--noise-mm", type=float, default=0.05)
    ap.add_argument("--size", default="200x160")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    size = tuple(int(x) for x in args.size.split("x"))
    runs = []
    for n in (int(x) for x in args.scans.split(",")):
        scans, truth = views(n, noise_m=args.noise_mm / 1000, size=size, seed=args.seed)
        diag = float(np.linalg.norm(np.ptp(np.asarray(blob().vertices), axis=0)))
        t0 = time.perf_counter()
        glob = register_globally(scans, options=GlobalOptions(voxel_m=0.003))
        t1 = time.perf_counter()
        kept = [i for i, p in enumerate(glob.poses) if p is not None]
        refined = register_views([scans[i].with_pose(glob.poses[i]) for i in kept], options=RegistrationOptions(
            voxel_m=0.0015, max_distances_m=(0.006, 0.003, 0.0015), graph="overlap", turntable_sigma_deg=None,
            max_correction_deg=5.0, max_correction_m=0.01, min_correspondences=50))
        t2 = time.perf_counter()
        row = {"scans": n, "left_out": len(glob.left_out), "pairs_tried": len(glob.pairs),
               "pairs_accepted": sum(p.accepted for p in glob.pairs), "diagonal_m": diag}
        for name, poses in (("global", glob.poses), ("refined", [None] * n)):
            if name == "refined":
                for k, i in enumerate(kept):
                    poses[i] = refined.poses[k]
            rot, trans = errors(poses, truth)
            row[name] = {"rotation_deg_median": float(np.median(rot)), "rotation_deg_max": float(rot.max()),
                         "translation_mm_median": float(np.median(trans) * 1e3),
                         "translation_mm_max": float(trans.max() * 1e3),
                         "translation_max_pct_diagonal": float(trans.max() / diag * 100)}
        row["global_s"], row["refine_s"] = t1 - t0, t2 - t1
        print(json.dumps(row), file=sys.stderr)
        runs.append(row)
    print(json.dumps({"noise_mm": args.noise_mm, "size": args.size, "runs": runs}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
