"""Benchmark: the default demo scan at 1280x1024, time per stage and per view.

Runs ``scanner demo`` (built-in object, default views) in a temporary folder
and prints one JSON object last: the median time per view of each stage
(render = the simulated camera's captures, decode, subpixel, triangulate,
register, integrate), and the ratio of the processing time per view to the
time a 60 Hz projector needs to show that view's patterns (one pattern a frame).

    python benchmarks/demo_pipeline.py [--views N] [--camera-width W] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import log, rounded  # noqa: E402

PROJECTOR_HZ = 60.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--views", type=int, default=16)
    ap.add_argument("--camera-width", type=int, default=1280)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, default=None, help="keep the demo output in this folder")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    from scanner.demo import DemoOptions, run_demo

    with tempfile.TemporaryDirectory() as tmp:
        out = args.keep or Path(tmp) / "demo"
        log(f"running the demo: {args.views} views at {args.camera_width} px into {out}")
        report = run_demo(DemoOptions(out_dir=out, views=args.views, seed=args.seed,
                                      camera_width=args.camera_width, progress=False))
        views = [json.loads(p.read_text()) for p in sorted((out / "frames").glob("view_*/view.json"))]
    n_patterns = len(views[0]["frames"])
    per_view = {k: v["median"] for k, v in report["per_view_s"].items()}
    render = statistics.median(v["timings_s"]["camera"] for v in views)
    write = statistics.median(v["timings_s"]["write_wait"] for v in views)
    register = report["timings_s"]["registration"] / report["views"]
    stages = {
        "render": render,
        "write_frames_wait": write,
        "load_frames": per_view.get("load_frames"),
        "decode": per_view["decode"],
        "subpixel": per_view["subpixel"],
        "triangulate": per_view["triangulate"],
        "register": register,
        "integrate": per_view["integrate"],
    }
    processing = sum(stages[k] for k in ("decode", "subpixel", "triangulate", "register", "integrate"))
    projection_s = n_patterns / PROJECTOR_HZ
    acc = report["accuracy"]
    result = {
        "camera": f"{args.camera_width}x{args.camera_width * 4 // 5}",
        "views": report["views"],
        "patterns_per_view": n_patterns,
        "stage_s_per_view_median": stages,
        "processing_s_per_view": processing,
        "projection_s_per_view_at_60hz": projection_s,
        "processing_to_projection_ratio": processing / projection_s,
        "total_s": report["timings_s"]["total"],
        "timings_s": report["timings_s"],
        "median_error_rel_diagonal": acc["relative_to_diagonal"]["accuracy_median"],
        "completeness": acc["completeness"],
        "f_score": acc["f_score"],
    }
    print(json.dumps(rounded(result, 4)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
