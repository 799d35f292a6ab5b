"""Benchmark: every scan method on the ideal, realistic and harsh simulated rigs, side by side.

For each rig profile (:mod:`sim.profiles`) the demo calibrates the simulated rig as a user would
(board printed and measured, projector latency, camera, projector, response, axis, lasers) and
scans the built-in vase with each method (the structured-light methods share one calibration, as
in ``scanner demo --method all``; the laser sweep, with its own number of stops, is a demo of its
own with its own calibration session, laser planes included). A method that fails is recorded with the message
it stopped with (a :class:`calibration.errors.ScannerError`), which is a result, not a crash; any
other exception is a crash and is recorded as such. Prints one JSON object last:

``profiles[profile]``
    ``calibration``: estimated against true (camera and projector fx error %, principal point
    error px, RMS and the residual field's systematic part, camera-projector rotation and
    translation errors, axis direction error), the measured projector latency in frames, and how
    well the estimators' model can fit the true lenses at best (``lens_fit_rms_px``);
    ``methods[method]``: ``status`` ("ok", "stopped: ..." or "crashed: ..."), over the observed
    surface the median error (mm and % of the diagonal), completeness and F-score, the same
    with the true calibration and the ratio estimated/true, the whole-mesh median and
    completeness, the synthesised share of the mesh, watertightness, the genus beside the
    truth's, capture and reconstruction seconds.
``render_cost[profile]``
    measured side by side in this process at ``--render-width``: the projector latency the rig
    measures (``settle_frames``), median ms per captured frame and per pattern (the pattern's
    discarded frames included), and the per-pattern cost relative to the ideal rig's.

    python benchmarks/realism.py [--camera-width 640] [--views 16] [--laser-views 180]
                                 [--profiles ideal,realistic,harsh]
                                 [--methods gray,phase,colour,laser,active-stereo,sl-stereo]
                                 [--keep DIR]
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit_json, log

METHODS = ("gray", "phase", "colour", "laser", "active-stereo", "sl-stereo")
PROFILES = ("ideal", "realistic", "harsh")


def _mm(x):
    return None if x is None else 1000.0 * x


def _method_row(report: dict) -> dict:
    m = report["methods"][report["method"]]
    seen = m.get("observed") or {}
    true = m.get("observed_true_calibration") or {}
    acc = m["accuracy"]
    a, b = seen.get("accuracy_median_m"), true.get("accuracy_median_m")
    return {
        "status": "ok",
        "median_error_mm": _mm(a),
        "median_error_pct_diagonal": None if a is None else 100.0 * a / seen["diagonal_m"],
        "completeness_observed": seen.get("completeness"), "f_score_observed": seen.get("f_score"),
        "observed_share_of_truth": seen.get("observed_share"),
        "median_error_mm_true_calibration": _mm(b),
        "estimated_over_true": None if not a or not b else a / b,
        "whole_mesh_median_error_mm": _mm(acc.get("accuracy_median_m")),
        "whole_mesh_completeness": acc.get("completeness"),
        "synthesised_share": m["synthesised"]["synthesised_share"],
        "watertight": m["mesh"]["watertight"], "genus": m["genus"]["mesh"], "genus_truth": m["genus"]["truth"],
        "capture_s": m["timings_s"].get("capture"), "reconstruct_s": m["timings_s"].get("reconstruct"),
    }


def _calibration_row(report: dict) -> dict:
    c = report.get("calibration")
    if not c:
        return {}
    q = c.get("quality", {})
    field = (q.get("camera") or {}).get("residual_field") or {}
    return {
        "camera_fx_error_pct": c["camera"]["fx"]["error_percent"], "camera_cx_error_px": c["camera"]["cx"]["error_px"],
        "camera_cy_error_px": c["camera"]["cy"]["error_px"], "camera_rms_px": c["camera"]["rms_px"],
        "camera_residual_field_systematic_px": field.get("systematic_rms_px"),
        "camera_residual_field_noise_px": field.get("noise_rms_px"),
        "camera_views_rejected": (q.get("camera") or {}).get("rejected"),
        "projector_fx_error_pct": c.get("projector", {}).get("fx", {}).get("error_percent"),
        "projector_cy_error_px": c.get("projector", {}).get("cy", {}).get("error_px"),
        "projector_rms_px": c.get("projector", {}).get("rms_px"),
        "camera_projector_rotation_error_deg": c.get("camera_from_projector", {}).get("rotation_error_deg"),
        "camera_projector_translation_error_mm": c.get("camera_from_projector", {}).get("translation_error_mm"),
        "axis_direction_error_deg": c["turntable"]["axis_direction_error_deg"],
        "projector_gamma": c.get("projector_gamma"),
        "projector_latency_frames": (q.get("projector_latency") or {}).get("frames"),
        "board_as_measured": q.get("board"),
    }


def render_cost(camera_width: int, profiles: list[str], patterns: int = 12) -> dict:
    """Median milliseconds per captured frame and per pattern (with the frames a late projector needs
    discarded: the measured latency), each profile in turn in this one process, on the same patterns."""
    import numpy as np

    from scanner.decoding.graycode import gray_code_sequence
    from scanner.rig_calibration.projector_latency import measure_latency
    from sim.rig import open_simulated_rig

    seq = gray_code_sequence(1024, 768)
    out = {}
    for profile in profiles:
        with open_simulated_rig(camera_width=camera_width, profile=profile) as rig:
            settle = measure_latency(rig.camera, rig.projector).frames
            rig.projector.show(seq.image(0))
            rig.camera.capture()                       # geometry pass and caches, not timed
            frame_ms, pattern_ms = [], []
            for i in range(1, patterns + 1):
                t0 = time.perf_counter()
                rig.projector.show(seq.image(i))
                for _ in range(settle + 1):
                    t1 = time.perf_counter()
                    rig.camera.capture()
                    frame_ms.append(1e3 * (time.perf_counter() - t1))
                pattern_ms.append(1e3 * (time.perf_counter() - t0))
        out[profile] = {"settle_frames": settle, "frame_ms": float(np.median(frame_ms)),
                        "pattern_ms": float(np.median(pattern_ms))}
    base = out.get("ideal", {}).get("pattern_ms")
    for row in out.values():
        row["pattern_cost_vs_ideal"] = None if not base else row["pattern_ms"] / base
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--camera-width", type=int, default=640)
    ap.add_argument("--views", type=int, default=16, help="stops of the structured-light methods")
    ap.add_argument("--laser-views", type=int, default=180, help="stops of the laser sweep")
    ap.add_argument("--profiles", default=",".join(PROFILES))
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--keep", type=Path, default=None, help="keep the output in this folder")
    ap.add_argument("--render-width", type=int, default=1280, help="camera width of the render-cost measurement")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    from calibration.errors import ScannerError
    from scanner.demo.run import DemoOptions, run_demo
    from sim.rig import open_simulated_rig

    profiles = [p for p in args.profiles.split(",") if p]
    methods = [m for m in args.methods.split(",") if m]
    out: dict = {"camera_width": args.camera_width, "views": args.views, "laser_views": args.laser_views,
                 "object": "built-in vase", "profiles": {}}
    log(f"render cost per pattern at {args.render_width} px")
    out["render_cost"] = render_cost(args.render_width, profiles)
    out["render_cost"]["camera_width"] = args.render_width
    with tempfile.TemporaryDirectory() as tmp:
        top = args.keep or Path(tmp)
        for profile in profiles:
            fits = open_simulated_rig(camera_width=args.camera_width, profile=profile).ground_truth.lens_fits()
            entry: dict = {"lens_fit_rms_px": {k: v["rms_px"] for k, v in fits.items()}, "methods": {}}
            for method in methods:
                views = args.laser_views if method == "laser" else args.views
                log(f"{profile} / {method}: {views} stops at {args.camera_width} px")
                t0 = time.perf_counter()
                try:
                    folder = top / (f"{profile}-laser" if method == "laser" else profile)
                    report = run_demo(DemoOptions(out_dir=folder, methods=(method,), views=views,
                                                  camera_width=args.camera_width, rig_profile=profile,
                                                  progress=False))
                    entry["methods"][method] = _method_row(report)
                    entry.setdefault("calibration", _calibration_row(report))
                except ScannerError as e:
                    entry["methods"][method] = {"status": f"stopped: {e}"}
                except Exception as e:   # noqa: BLE001  (recorded: the benchmark's point is to find these)
                    log(traceback.format_exc())
                    entry["methods"][method] = {"status": f"crashed: {type(e).__name__}: {e}"}
                entry["methods"][method]["wall_s"] = time.perf_counter() - t0
            out["profiles"][profile] = entry
    emit_json(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
