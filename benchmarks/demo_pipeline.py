"""Benchmark: the default demo scan at 1280x1024, time per stage and per view.

Runs ``scanner demo`` (built-in object, default views) in a temporary folder
and prints one JSON object last: the median time per view of each stage
(capture = the simulated camera's frames per view, decode, subpixel, triangulate,
register, integrate), and the ratio of the processing time per view to the
time a 60 Hz projector needs to show that view's patterns (one pattern a frame). The demo
now calibrates first; its accuracy with the estimated and with the true calibration are both given.

    python benchmarks/demo_pipeline.py [--views N] [--camera-width W] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import log, rounded

PROJECTOR_HZ = 60.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--views", type=int, default=16)
    ap.add_argument("--camera-width", type=int, default=1280)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, default=None, help="keep the demo output in this folder")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    from scanner.demo.run import DemoOptions, run_demo

    with tempfile.TemporaryDirectory() as tmp:
        out = args.keep or Path(tmp) / "demo"
        log(f"running the demo: {args.views} views at {args.camera_width} px into {out}")
        report = run_demo(DemoOptions(out_dir=out, views=args.views, seed=args.seed,
                                      camera_width=args.camera_width, progress=False))
    gray = report["methods"]["gray"]
    n_patterns = gray["frames_per_view"]
    per_view = {k: v["median"] for k, v in gray["per_view_s"].items()}
    views = gray["views"]
    stages = {
        "capture": gray["timings_s"]["capture"] / views,
        "decode": per_view.get("decode"),
        "subpixel": per_view.get("subpixel"),
        "triangulate": per_view.get("triangulate"),
        "register": gray["timings_s"].get("reconstruct_registration", 0.0) / views,
        "integrate": per_view.get("integrate"),
    }
    processing = sum(stages[k] or 0.0 for k in ("decode", "subpixel", "triangulate", "register", "integrate"))
    projection_s = n_patterns / PROJECTOR_HZ
    acc = report["accuracy"]
    true = report.get("accuracy_true_calibration", {})
    result = {
        "camera": f"{args.camera_width}x{args.camera_width * 4 // 5}",
        "views": views,
        "patterns_per_view": n_patterns,
        "stage_s_per_view_median": stages,
        "processing_s_per_view": processing,
        "projection_s_per_view_at_60hz": projection_s,
        "processing_to_projection_ratio": processing / projection_s,
        "total_s": report["timings_s"]["total"],
        "timings_s": report["timings_s"],
        "median_error_rel_diagonal": acc["relative_to_diagonal"]["accuracy_median"],
        "median_error_rel_diagonal_true_calibration": (true.get("relative_to_diagonal") or {}).get("accuracy_median"),
        "completeness": acc["completeness"],
        "f_score": acc["f_score"],
    }
    print(json.dumps(rounded(result, 4)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
