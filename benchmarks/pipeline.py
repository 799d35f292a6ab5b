"""Benchmark: processing at the pace of capture, per stage and per view, on the simulated rig.

For each method (default gray and phase) it captures a session of the simulated
rig (1280x1024 camera, the built-in object, true calibration, 16 stations) with
streaming reconstruction (each station processed while the next is captured),
and measures:

* ``mesh_after_last_frame_s``: from the last station's record to the mesh on disk;
* per-stage milliseconds per view (load, decode, subpixel, triangulate with
  normals, normals alone, crop, integrate), medians over ``--runs`` runs on
  ``--stations`` stations, wall and CPU time, and the same stages with today's
  reference code (``tests/scanner/reference_kernels``, the numpy code before the
  compiled kernels) side by side, in the same run;
* the capture time of a station that the rig's ``[timing]`` implies (patterns /
  projector rate + latency + turn / speed + settling) and
  ``processing_to_capture_ratio``;
* frame read ms and bytes per frame for the session's format (Zstandard TIFF)
  and the previous one (PNG), the same frames;
* registration of all views offline (no alignments cached), medians of ``--runs``,
  against its target (``registration_16_views_s_target``: 1 s for the 16 views), and
  what was left of it after the last frame while streaming;
* TSDF integration as the fusion does it (``tsdf_integrate_ms_per_view``): every
  registered view, with its fusion weights, into one volume at the default voxel,
  ``--runs`` times; the median over views and runs, wall and CPU, against its target
  (``tsdf_integrate_ms_target``: 10 ms). The per-station ``integrate`` stage above is
  the first stations' calls only (mostly new blocks), kept beside the reference code.

The machine may be shared: compare the ratios measured side by side in one run,
read the medians with the raw runs, and re-run on a quiet machine for absolute
figures (``load_average`` says how busy it was). The last stdout line is one JSON
object (see benchmarks/README.md).

    .venv/bin/python benchmarks/pipeline.py [--methods gray,phase] [--views 16] [--camera-width 1280]
                                            [--runs 3] [--stations 3] [--keep DIR]
"""

# ruff: noqa: B023  (the timed lambdas are called at once, inside the loop that binds their variables)
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import logging
import os
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT))
from _common import emit_json, log  # noqa: E402

RIG = """
[camera]
backend = "sim"
[projector]
backend = "sim"
[turntable]
backend = "sim"
[scan]
method = "{method}"
views = {views}
[sim]
seed = 0
camera_width = {width}
"""


def timed(fn, runs: int):
    """(median wall ms, median CPU ms, wall runs, the last result) of ``fn`` after one warm-up."""
    result = fn()
    wall, cpu = [], []
    for _ in range(runs):
        c, t = time.process_time(), time.perf_counter()
        result = fn()
        wall.append((time.perf_counter() - t) * 1e3)
        cpu.append((time.process_time() - c) * 1e3)
    return statistics.median(wall), statistics.median(cpu), wall, result


def read_files(paths, sums):
    """What ``Session.load_frames`` does: read, check the SHA-256, decode, in the same two threads."""
    from scanner.io.frames import decode_frame

    def one(job):
        path, want = job
        data = path.read_bytes()
        if hashlib.sha256(data).hexdigest() != want:
            raise RuntimeError(f"{path}: checksum")
        return decode_frame(data, path.name)

    with ThreadPoolExecutor(min(4, os.cpu_count() or 1)) as pool:
        return np.stack(list(pool.map(one, zip(paths, sums))))


def frame_formats(session, index: int, tmp: Path, runs: int) -> dict:
    """Read ms and bytes per frame of one station in the session's format and as PNG (the previous one)."""
    from scanner.io.frames import write_frame

    rec = session.read_record(index)
    folder = session.station_dir(index)
    paths = [folder / f.file for f in rec.frames]
    frames = read_files(paths, [f.sha256 for f in rec.frames])
    out = {}
    for fmt, suffix in (("tiff-zstd", ".tif"), ("png", ".png")):
        if suffix == Path(paths[0]).suffix:
            these, sums = paths, [f.sha256 for f in rec.frames]
        else:
            these = [tmp / (p.stem + suffix) for p in paths]
            sums = [write_frame(p, f) for p, f in zip(these, frames)]
        write_wall, _, _, _ = timed(lambda: [write_frame(tmp / f"w{suffix}", f) for f in frames[:8]], 1)
        wall, cpu, raw, back = timed(lambda: read_files(these, sums), runs)
        assert np.array_equal(back, frames), fmt
        n = len(these)
        out[fmt] = {"read_ms_per_frame": wall / n, "read_cpu_ms_per_frame": cpu / n,
                    "bytes_per_frame": float(np.mean([p.stat().st_size for p in these])),
                    "write_ms_per_frame": write_wall / 8, "read_runs_ms_per_station": raw}
    out["frame"] = f"{frames.shape[2]}x{frames.shape[1]} {frames.dtype}"
    return out


def stage_times(method_name: str, session, stations: list[int], runs: int, calibration) -> dict:
    """Per-stage wall/CPU ms per view, new kernels and the reference code, on the session's frames."""
    from scanner.decoding.graycode import decode_gray_code
    from scanner.decoding.phase_decode import decode_phase_shift
    from scanner.decoding.stripe_subpixel import refine_stripes
    from scanner.fusion.tsdf import TsdfVolume
    from scanner.geometry.grid_normals import grid_normals
    from scanner.geometry.triangulation import triangulate
    from scanner.geometry.turntable_pose import turntable_from_camera
    from scanner.geometry.working_volume import WorkingVolume
    from scanner.sessions.reconstruct import default_voxel_m
    from scanner.sessions.start import session_method
    from tests.scanner.reference_kernels import graycode as ref_gray
    from tests.scanner.reference_kernels import stripe_subpixel as ref_sub
    from tests.scanner.reference_kernels import triangulation as ref_tri
    from tests.scanner.reference_kernels import tsdf as ref_tsdf
    from tests.scanner.reference_kernels import working_volume as ref_vol

    method = session_method(session)
    m = session.manifest
    seq = method.sequence(m.projector_size)
    volume = WorkingVolume(radius_m=m.working_radius_m, height_m=m.working_height_m)
    cam, proj, c_from_p = calibration.camera, calibration.projector, calibration.camera_from_projector
    voxel = default_voxel_m(m.camera_size[0])
    kinds = ("new", "previous")
    acc = {k: {} for k in kinds}
    raw = {k: {} for k in kinds}
    tsdf = {"new": TsdfVolume(voxel_m=voxel), "previous": ref_tsdf.TsdfVolume(voxel_m=voxel)}

    def add(kind, stage, r):
        acc[kind].setdefault(stage, {"wall": [], "cpu": []})
        acc[kind][stage]["wall"].append(r[0])
        acc[kind][stage]["cpu"].append(r[1])
        raw[kind].setdefault(stage, []).extend(r[2])
        return r[3]

    if method_name not in ("gray", "phase"):
        return _method_stage_times(method, session, stations, runs, calibration, volume, TsdfVolume(voxel_m=voxel))
    for index in stations:
        rec = session.read_record(index)
        names = [s.name for s in seq.specs]
        frames = add("new", "load", timed(lambda: session.load_frames(index, names), runs))
        pose = turntable_from_camera(calibration.camera_from_base, rec.angle_deg)
        for kind in kinds:
            new = kind == "new"
            if method_name == "gray":
                dec = add(kind, "decode", timed(lambda: (decode_gray_code if new else ref_gray.decode_gray_code)(
                    frames, seq), runs))
                refine = refine_stripes if new else ref_sub.refine_stripes
                px, py = add(kind, "subpixel", timed(lambda: (
                    refine(dec.column, dec.column_valid, frames, seq, axis="col")[0],
                    refine(dec.row, dec.row_valid, frames, seq, axis="row")[0]), runs))
                conf = np.where(dec.row_valid, np.minimum(dec.column_margin, dec.row_margin), dec.column_margin)
            else:
                dec = add(kind, "decode", timed(lambda: decode_phase_shift(frames, seq, options=(
                    method.options.view_options().decode)), runs))
                px, py = dec.column, dec.row
                conf = np.where(dec.row_valid, np.minimum(dec.column_confidence, dec.row_confidence),
                                dec.column_confidence)
            tri = triangulate if new else ref_tri.triangulate
            scan = add(kind, "triangulate", timed(lambda: tri(cam, proj, c_from_p, px, py, confidence=conf), runs))
            normals = grid_normals if new else ref_tri.grid_normals
            add(kind, "normals", timed(lambda: normals(scan.points, scan.valid), runs))
            posed = scan.with_pose(pose)
            crop = volume.crop if new else (lambda s: ref_vol.crop(volume, s))
            cropped = add(kind, "crop", timed(lambda: crop(posed), runs))
            t = tsdf[kind]
            # Integrated once per station (a volume growing as in a scan): wall and CPU of that call.
            c0, t0 = time.process_time(), time.perf_counter()
            t.integrate(cropped)
            add(kind, "integrate", ((time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3,
                                    [(time.perf_counter() - t0) * 1e3], None))
        acc["previous"]["load"] = acc["new"]["load"]        # the format comparison is separate
    out = {}
    for kind in kinds:
        out[kind] = {stage: {"wall_ms": statistics.median(v["wall"]), "cpu_ms": statistics.median(v["cpu"])}
                     for stage, v in acc[kind].items()}
    out["raw_wall_ms"] = raw
    return out


def _method_stage_times(method, session, stations, runs, calibration, volume, tsdf) -> dict:
    """Other methods (colour): the method's own stage timings of each station (no reference code)."""
    from scanner.methods.base import StationFrames
    from scanner.sessions.streaming import _OneStation

    acc: dict = {}
    for index in stations:
        rec = session.read_record(index)
        reader = _OneStation(session, StationFrames(index, rec.angle_deg, tuple(f.name for f in rec.frames)))
        for _ in range(runs):
            c, t = time.process_time(), time.perf_counter()
            (ms,) = list(method.range_scans(reader, calibration, volume=volume))
            acc.setdefault("view_total", {"wall": [], "cpu": []})
            acc["view_total"]["wall"].append((time.perf_counter() - t) * 1e3)
            acc["view_total"]["cpu"].append((time.process_time() - c) * 1e3)
            for k, v in ms.timings_s.items():
                acc.setdefault(k, {"wall": [], "cpu": []})["wall"].append(v * 1e3)
        c, t = time.process_time(), time.perf_counter()
        tsdf.integrate(ms.scan)
        acc.setdefault("integrate", {"wall": [], "cpu": []})
        acc["integrate"]["wall"].append((time.perf_counter() - t) * 1e3)
        acc["integrate"]["cpu"].append((time.process_time() - c) * 1e3)
    new = {k: {"wall_ms": statistics.median(v["wall"]),
               "cpu_ms": statistics.median(v["cpu"]) if v["cpu"] else None} for k, v in acc.items()}
    # The per-view path: the view's load and processing (view_total) plus the integration.
    return {"new": new, "previous": {}, "raw_wall_ms": {k: v["wall"] for k, v in acc.items()},
            "sum": ("view_total", "integrate")}


def _pose_shift(a, b) -> tuple[float, float]:
    """(millidegrees, um) between two poses: the rotation, and the largest move of the working volume's corners."""
    from calibration import frames

    e = np.asarray(a) @ frames.invert(np.asarray(b))
    corners = np.array([[x, y, z] for x in (-0.17, 0.17) for y in (-0.17, 0.17) for z in (0.0, 0.27)])
    return frames.rotation_angle_deg(e) * 1e3, float(np.abs(frames.apply(e, corners) - corners).max() * 1e6)


def tsdf_integration(scans, session, runs: int) -> dict:
    """Median wall and CPU ms per view of fusing ``scans`` (registered) as the fusion does, ``runs`` times."""
    from scanner.fusion.tsdf import TsdfVolume
    from scanner.fusion.weights import fusion_weights
    from scanner.sessions.reconstruct import default_options

    options = default_options(session)
    weights = [fusion_weights(s, options=options.weights) for s in scans]
    TsdfVolume(voxel_m=options.voxel_m).integrate(scans[0], weights[0])       # compiled kernels loaded
    wall, cpu = [], []
    for _ in range(runs):
        volume = TsdfVolume(voxel_m=options.voxel_m)
        for scan, w in zip(scans, weights):
            c, t = time.process_time(), time.perf_counter()
            volume.integrate(scan, w)
            wall.append((time.perf_counter() - t) * 1e3)
            cpu.append((time.process_time() - c) * 1e3)
    return {"wall_ms": statistics.median(wall), "cpu_ms": statistics.median(cpu), "voxel_m": options.voxel_m,
            "views": len(scans), "runs": runs, "blocks": volume.block_count}


def capture_session(method: str, views: int, width: int, folder: Path):
    """A streamed capture of the simulated rig; returns (session, reconstruction, capture wall s)."""
    from scanner.sessions.start import start_scan
    from scanner.sessions.streaming import StreamingReconstruction

    rig_path = folder / f"{method}.toml"
    rig_path.write_text(RIG.format(method=method, views=views, width=width))
    t = time.perf_counter()
    outcome = start_scan(rig_path, folder / f"scan_{method}", progress=False,
                         stream=lambda s: StreamingReconstruction(s))
    captured = time.perf_counter() - t
    result = outcome.streaming.finish()
    return outcome.session, result, captured


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--methods", default="gray,phase")
    ap.add_argument("--views", type=int, default=16)
    ap.add_argument("--camera-width", type=int, default=1280)
    ap.add_argument("--runs", type=int, default=3, help="timed runs per stage and station (median)")
    ap.add_argument("--stations", type=int, default=3, help="stations whose stages are timed")
    ap.add_argument("--keep", type=Path, default=None, help="keep the sessions in this folder")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    from scanner.registration.multiview import register_views
    from scanner.sessions.reconstruct import default_options
    from scanner.sessions.rig_file import rig_timing
    from scanner.sessions.start import session_rig_file

    result: dict = {"camera_width": args.camera_width, "views": args.views, "runs": args.runs,
                    "load_average_start": list(os.getloadavg()), "cpus": os.cpu_count(), "methods": {}}
    with tempfile.TemporaryDirectory(prefix="scanner-pipeline-") as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        for method in [m.strip() for m in args.methods.split(",") if m.strip()]:
            log(f"{method}: capturing {args.views} stations at {args.camera_width} px with streaming")
            session, recon, capture_s = capture_session(method, args.views, args.camera_width, folder)
            m = session.manifest
            timing = rig_timing(session_rig_file(session), m.devices.get("rig"))
            frames = len(m.stations[0].frames)
            step = 360.0 / len(m.stations)
            capture_per_view = timing.station_s(frames, step)
            stations = list(range(min(args.stations, len(m.stations))))
            log(f"{method}: timing the stages on stations {stations}, {args.runs} runs each")
            stages = stage_times(method, session, stations, args.runs, session.calibration)
            per_view = stages.get("sum", ("load", "decode", "subpixel", "triangulate", "crop", "integrate"))
            processing = sum(stages["new"][s]["wall_ms"] for s in per_view if s in stages["new"])
            processing_cpu = sum(stages["new"][s]["cpu_ms"] or 0.0 for s in per_view if s in stages["new"])
            previous = sum(stages["previous"][s]["wall_ms"] for s in per_view if s in stages["previous"])
            log(f"{method}: registration of {len(recon.scans)} views offline")
            reg_options = default_options(session).registration
            reg_wall, reg_cpu, reg_runs, default = timed(lambda: register_views(recon.scans, options=reg_options),
                                                         args.runs)
            coarse_options = dataclasses.replace(reg_options, coarse_voxel_m=2 * reg_options.voxel_m,
                                                 coarse_stages=len(reg_options.max_distances_m) - 1)
            coarse_wall, coarse_cpu, coarse_runs, coarse = timed(
                lambda: register_views(recon.scans, options=coarse_options), args.runs)
            coarse_shift = [_pose_shift(a, b) for a, b in zip(coarse.poses, default.poses)]
            log(f"{method}: TSDF integration of {len(recon.scans)} views, {args.runs} runs")
            tsdf = tsdf_integration(recon.scans, session, args.runs)
            formats = frame_formats(session, 0, folder, args.runs)
            result["methods"][method] = {
                "frames_per_view": frames,
                "stage_ms_per_view": stages["new"],
                "previous_stage_ms_per_view": stages["previous"],
                "stage_runs_wall_ms": stages["raw_wall_ms"],
                "processing_ms_per_view": processing,
                "processing_cpu_ms_per_view": processing_cpu,
                "previous_processing_ms_per_view": previous,
                "capture_s_per_view": capture_per_view,
                "capture_timing": {k: getattr(timing, k) for k in timing.__dataclass_fields__},
                "processing_to_capture_ratio": processing / 1e3 / capture_per_view,
                "previous_processing_to_capture_ratio": previous / 1e3 / capture_per_view if previous else None,
                "mesh_after_last_frame_s": recon.timings_s.get("mesh_after_last_frame"),
                "mesh_after_last_frame_cpu_s": recon.timings_s.get("mesh_after_last_frame_cpu"),
                "after_last_frame_s": {k: recon.timings_s.get(k) for k in ("registration", "fusion_meshing")},
                "simulated_capture_wall_s": capture_s,
                "registration_offline_s": reg_wall / 1e3, "registration_offline_cpu_s": reg_cpu / 1e3,
                "registration_offline_runs_s": [r / 1e3 for r in reg_runs],
                # The opt-in coarse stages (RegistrationOptions.coarse_voxel_m, twice the voxel, every stage but the last):
                # time, and how far its poses are from the default's.
                "registration_offline_coarse_s": coarse_wall / 1e3, "registration_offline_coarse_cpu_s": coarse_cpu / 1e3,
                "registration_offline_coarse_runs_s": [r / 1e3 for r in coarse_runs],
                "registration_coarse_pose_shift_max": {"millideg": max(d for d, _ in coarse_shift),
                                                       "um": max(mm for _, mm in coarse_shift)},
                "tsdf_integrate_ms_per_view": tsdf["wall_ms"], "tsdf_integrate_cpu_ms_per_view": tsdf["cpu_ms"],
                "tsdf_integration": tsdf,
                "frame_formats": formats,
                "mesh_triangles": len(recon.triangles),
            }
            log(f"{method}: processing {processing:.0f} ms/view (previous code {previous:.0f}), capture "
                f"{capture_per_view:.2f} s/view: ratio {processing / 1e3 / capture_per_view:.3f}; mesh "
                f"{result['methods'][method]['mesh_after_last_frame_s']:.1f} s after the last frame")
    result["load_average_end"] = list(os.getloadavg())
    for key in ("processing_to_capture_ratio", "mesh_after_last_frame_s"):
        result[key] = {m: r[key] for m, r in result["methods"].items()}
    # Issue 16's fusion and registration targets (wall time; the CPU figures say what a quiet machine would take).
    result["tsdf_integrate_ms_per_view"] = {m: r["tsdf_integrate_ms_per_view"] for m, r in result["methods"].items()}
    result["tsdf_integrate_ms_target"] = 10
    result["tsdf_integrate_met"] = {m: v <= 10 for m, v in result["tsdf_integrate_ms_per_view"].items()}
    result["registration_16_views_s"] = {m: r["registration_offline_s"] for m, r in result["methods"].items()}
    result["registration_16_views_s_target"] = 1
    result["registration_met"] = {m: v <= 1 for m, v in result["registration_16_views_s"].items()}
    emit_json(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
