"""Benchmark: every scan method on the same simulated scene, decode time and accuracy side by side.

Runs :func:`scanner.demo.run.run_demo` with ``methods=("gray", "phase", "colour",
"laser")`` on one simulated rig (built-in vase, by default multi-coloured so
the colour method has its hard case; the same frames' geometry for all), and
prints one JSON object last: per method the frames per stop, the stops, the
median decode/triangulation time per range scan, capture and reconstruction
times, the mesh's median error against the ground truth (absolute and
relative to the bounding-box diagonal), completeness, F-score, and each
method's error relative to the Gray-code method's measured in the same run.

    python benchmarks/methods.py [--camera-width 1280] [--views 16] [--laser-views 180]
                                 [--estimated-calibration] [--grey-object] [--keep DIR]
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

METHODS = ("gray", "phase", "colour", "laser")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--camera-width", type=int, default=1280)
    ap.add_argument("--views", type=int, default=16, help="stops of the structured-light methods")
    ap.add_argument("--laser-views", type=int, default=180, help="stops of the laser sweep")
    ap.add_argument("--estimated-calibration", action="store_true",
                    help="calibrate the rig first (default: the true calibration, to compare decoders alone)")
    ap.add_argument("--grey-object", action="store_true", help="a uniform grey vase instead of colour patches")
    ap.add_argument("--keep", type=Path, default=None, help="keep the output in this folder")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    from scanner.demo.run import DemoOptions, run_demo

    rig_options = {} if args.grey_object else {"object_colour": "patches"}
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        top = args.keep or Path(tmp)
        for method in METHODS:
            views = args.laser_views if method == "laser" else args.views
            log(f"{method}: {views} stops at {args.camera_width} px")
            report = run_demo(DemoOptions(out_dir=top / method, methods=(method,), views=views,
                                          camera_width=args.camera_width, rig_options=rig_options,
                                          true_calibration=not args.estimated_calibration, progress=False))
            m = report["methods"][method]
            acc = m["accuracy"]
            per_view = {k: v["median"] for k, v in m.get("per_view_s", {}).items()}
            rows[method] = {
                "frames_per_stop": m["frames_per_view"], "stops": m["views"],
                "decode_s_per_scan_median": per_view.get("decode", per_view.get("stripes")),
                "triangulate_s_per_scan_median": per_view.get("triangulate"),
                "capture_s": m["timings_s"]["capture"], "reconstruct_s": m["timings_s"]["reconstruct"],
                "median_error_mm": None if acc["accuracy_median_m"] is None else 1000 * acc["accuracy_median_m"],
                "median_error_pct_diagonal": 100 * acc["relative_to_diagonal"]["accuracy_median"],
                "completeness": acc["completeness"], "f_score": acc["f_score"],
                "watertight": m["mesh"]["watertight"],
            }
    gray = rows["gray"]["median_error_mm"]
    for row in rows.values():
        row["error_relative_to_gray"] = None if not gray or row["median_error_mm"] is None \
            else row["median_error_mm"] / gray
    result = {"camera_width": args.camera_width, "object": "grey vase" if args.grey_object else "colour patches",
              "calibration": "estimated" if args.estimated_calibration else "true", "methods": rows}
    print(json.dumps(rounded(result, 5)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
