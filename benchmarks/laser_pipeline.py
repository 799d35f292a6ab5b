"""Benchmark: laser-stripe extraction per frame at 1280x1024, and a whole simulated laser scan's accuracy.

1. Stripe: one laser-off and one laser-on frame of the simulated rig at
   1280x1024 (built-in vase, laser 0); the time of ``laser_signal`` +
   ``find_stripe`` (with the working-volume mask) per frame, for both sub-pixel
   methods, plus the ray-plane triangulation of the stripe, median of ``--runs``.
2. Scan: :func:`scanner.demo.run.run_demo` with the laser method, ``--views`` stations at
   ``--camera-width`` (the true calibration, laser planes included), scored against the
   ground truth: the mesh's median error relative to the bounding-box diagonal
   (target <= 0.1 %), and the range-scan points' median distance to the truth.

    python benchmarks/laser_pipeline.py [--runs 5] [--views 320] [--camera-width 1280] [--skip-scan] [--keep DIR]

The last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import log, rounded, time_ms


def _extract(on, off, allowed, options):
    from scanner.decoding.laser_stripe import find_stripe, laser_signal

    return find_stripe(laser_signal(on, off), allowed=allowed, options=options)


def stripe_benchmark(runs: int) -> dict:
    from drivers.registry import open_rig
    from scanner.decoding.laser_stripe import StripeOptions
    from scanner.geometry.laser_triangulation import triangulate_pixels
    from scanner.geometry.working_volume import WorkingVolume
    from scanner.views.laser_sectors import allowed_pixels
    from sim.render.laser_sheets import true_laser_planes

    rig = open_rig("sim", camera_width=1280)
    plane = true_laser_planes(rig.laser.source.world.config, rig.laser.config)[0]
    with rig:
        rig.turntable.set_motor(True)
        rig.turntable.home()
        rig.turntable.rotate_to(30.0)
        off = rig.camera.capture().image
        rig.laser.set_laser(0, True)
        on = rig.camera.capture().image
    cal = rig.calibration
    volume = WorkingVolume(radius_m=rig.description["working_radius_m"], height_m=rig.description["working_height_m"])
    t0 = time.perf_counter()
    allowed = allowed_pixels(cal.camera, plane, cal.camera_from_base, volume)
    mask_ms = (time.perf_counter() - t0) * 1e3
    out = {"frame": f"{on.shape[1]}x{on.shape[0]}", "allowed_mask_ms_once_per_scan": mask_ms}
    for method in ("centroid", "gaussian"):
        options = StripeOptions(method=method)
        ms, _, stripe = time_ms(functools.partial(_extract, on, off, allowed, options), runs)
        out[f"stripe_{method}_ms"] = ms
        out[f"stripe_{method}_rows"] = stripe.count
    xy = stripe.pixels()[0]
    out["triangulate_ms"], _, _ = time_ms(lambda: triangulate_pixels(cal.camera, xy, plane), runs)
    return out


def scan_benchmark(views: int, camera_width: int, keep: Path | None) -> dict:
    from scanner.demo.evaluation import distances_to_mesh
    from scanner.demo.run import DemoOptions, run_demo
    from scanner.geometry.range_scan import RangeScan
    from scanner.io.ply import read_ply

    with tempfile.TemporaryDirectory() as tmp:
        top = keep or Path(tmp) / "laser"
        log(f"laser scan: {views} stations at {camera_width} px into {top}")
        t0 = time.perf_counter()
        demo = run_demo(DemoOptions(out_dir=top, methods=("laser",), views=views, camera_width=camera_width,
                                    true_calibration=True, progress=False))
        report = demo["methods"]["laser"]
        out = top / "scan_laser"
        wall = time.perf_counter() - t0
        truth = read_ply(out / "ground_truth" / "object_placed.ply")
        labels = json.loads((out / "scans" / "index.json").read_text())["scans"]
        pts = np.concatenate([RangeScan.load(out / "scans" / f"{k}.npz").world_points()[0] for k in labels])
        d = distances_to_mesh(pts, truth.vertices, truth.triangles)
    acc = report["accuracy"]
    return {"views": views, "camera_width": camera_width, "voxel_m": report["voxel_m"], "wall_s": wall,
            "timings_s": report["timings_s"],
            "mesh_median_error_mm": 1000 * acc["accuracy_median_m"],
            "mesh_median_error_pct_diagonal": 100 * acc["relative_to_diagonal"]["accuracy_median"],
            "mesh_p90_error_mm": 1000 * acc["accuracy_p90_m"], "precision": acc["precision"],
            "completeness": acc["completeness"], "f_score": acc["f_score"], "diagonal_m": acc["diagonal_m"],
            "points": len(pts), "points_median_error_mm": float(1000 * np.median(d)),
            "points_median_error_pct_diagonal": float(100 * np.median(d) / acc["diagonal_m"]),
            "meets_0p1_pct_target_true_calibration": bool(acc["relative_to_diagonal"]["accuracy_median"] <= 0.001)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--views", type=int, default=320)
    ap.add_argument("--camera-width", type=int, default=1280)
    ap.add_argument("--skip-scan", action="store_true", help="only the stripe timing")
    ap.add_argument("--keep", type=Path, default=None, help="keep the scan session in this folder")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    result = {"stripe": stripe_benchmark(args.runs)}
    log("stripe:", json.dumps(rounded(result["stripe"])))
    if not args.skip_scan:
        result["scan"] = scan_benchmark(args.views, args.camera_width, args.keep)
    print(json.dumps(rounded(result)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
