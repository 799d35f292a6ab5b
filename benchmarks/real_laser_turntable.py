"""Benchmark: the real desktop-turntable laser capture, imported and reconstructed, with its figures.

    python benchmarks/real_laser_turntable.py [--data DIR] [--voxel-mm 2] [--laser-views N] [--keep DIR]

``scanner import`` (camera, laser plane and turntable axis estimated from the capture's own
images) then ``scanner reconstruct``, timed in this process (wall and CPU seconds, so a busy
machine can be told from a slow program), and the figures that need no ground truth
(:func:`scanner.sessions.consistency.self_consistency`). Needs ``../shared/data/laser/desktop_turntable``
(or ``--data``). The last stdout line is one JSON object (keys in ``benchmarks/README.md``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import log

ROOT = Path(__file__).resolve().parents[1]


def _data_default() -> Path:
    for p in ROOT.parents:
        if (p / "shared" / "data").is_dir():
            return p / "shared" / "data" / "laser" / "desktop_turntable"
    return ROOT.parent / "shared" / "data" / "laser" / "desktop_turntable"


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, round(time.perf_counter() - w, 2), round(time.process_time() - c, 2)


def _largest_correction(registration) -> dict | None:
    """The largest pose correction registration made (degrees, mm), if it reports per-view corrections."""
    views = getattr(registration, "views", None)
    if not views:
        return None
    return {"deg": round(max(v.angle_deg for v in views), 4), "mm": round(max(v.translation_mm for v in views), 4)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=_data_default())
    ap.add_argument("--voxel-mm", type=float, default=None, help="fusion voxel (default: scanner reconstruct's)")
    ap.add_argument("--laser-views", type=int, default=None, help="use at most this many laser calibration images")
    ap.add_argument("--keep", type=Path, default=None, help="write the session here and keep it")
    args = ap.parse_args()
    from dataclasses import replace

    from scanner.importers import import_capture
    from scanner.sessions.consistency import self_consistency
    from scanner.sessions.folder import Session
    from scanner.sessions.reconstruct import default_options, reconstruct_session

    if not args.data.is_dir():
        print(json.dumps({"error": f"{args.data} is absent"}))
        return 1
    tmp = None if args.keep else Path(tempfile.mkdtemp(prefix="bench-turntable-"))
    out = args.keep or tmp / "session"
    try:
        options = {} if args.laser_views is None else {"laser_views": str(args.laser_views)}
        log("importing", args.data)
        _, import_wall, import_cpu = _timed(lambda: import_capture(args.data, out, options=options))
        session = Session(out)
        rec_options = default_options(session)
        if args.voxel_mm is not None:
            rec_options = replace(rec_options, voxel_m=args.voxel_mm / 1000.0)
        log("reconstructing")
        rec, rec_wall, rec_cpu = _timed(lambda: reconstruct_session(session, options=rec_options, progress=False))
        figures = self_consistency(out)
        q = session.calibration.quality
        tt = q["turntable"]
        cam = session.calibration.camera
        report = {
            "frames": len(session.stations), "camera": f"{cam.width}x{cam.height}",
            "voxel_mm": rec_options.voxel_m * 1000,
            "camera_rms_px": round(q["camera"]["rms_px"], 4), "camera_views": q["camera"]["views_used"],
            "fx_fy_cx_cy": [round(float(v), 2) for v in (cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2])],
            "stored_calibration_difference_pct": json.loads((out / "import.json").read_text())
            .get("stored_calibration_difference"),
            "laser_residual_mm": round(q["laser"][0]["residual_mm"], 4), "laser_views": q["laser"][0]["views"],
            "axis_residual_rms_mm": tt["residual_rms_mm"], "axis_residual_max_mm": tt["residual_max_mm"],
            "axis_direction_camera": [round(float(v), 5) for v in session.calibration.camera_from_base[:3, 2]],
            "platform_normal_vs_axis_deg": round(tt["platform_normal_angle_deg"], 4), "sense": tt["sense"],
            "marker_size_mm": tt["marker_size_mm"], "marker_scale_factor": tt.get("scale_factor"),
            "angle_error_rms_deg": round(tt["angle_error_rms_deg"], 4),
            "markers_adjacent": tt["check_on_scan_frames"]["adjacent"],
            **figures,
            "registration_largest_correction": _largest_correction(rec.registration),
            "import_wall_s": import_wall, "import_cpu_s": import_cpu, "reconstruct_wall_s": rec_wall,
            "reconstruct_cpu_s": rec_cpu, "calibration_timings_s": q.get("timings_s"),
            "reconstruct_stages_s": {k: round(v, 2) for k, v in rec.timings_s.items()},
        }
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps(report, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
