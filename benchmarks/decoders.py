"""Benchmark: decode time and accuracy of the structured-light decoders on one simulated view.

Scene: the simulated rig (``drivers.registry.open_rig("sim")``), its default
1280x1024 camera, 1024x768 projector and built-in object, one view at
turntable angle 0. The same view is captured with each method's sequence:

* ``gray_integer``: Gray code with inverses (42 frames), integer projector pixels;
* ``gray_subpixel``: the same frames, stripe edges refined (``scanner.decoding.stripe_subpixel``);
* ``phase_gray``: 8-step phase shifting, period 8 px, complementary Gray-code unwrapping (50 frames);
* ``phase_temporal``: 8-step phase, period 8 px, multi-frequency (4-step coarse levels) unwrapping (34 frames);
* ``opencv_sinusoidal`` (peer process, OpenCV contrib): ``SinusoidalPattern`` with its own
  three PSP patterns (period 8 px: 128 periods), ``computePhaseMap`` + ``unwrapPhaseMap``;
  and ``ours_three_step``: :func:`scanner.decoding.phase_decode.wrapped_phase` on the very same 3 frames.

Per method: decode time (median of ``--runs`` after a warm-up), the per-pixel
projector-coordinate error against the simulator's truth (column = the axis
across the baseline that carries depth, and the larger of column and row
errors), the fraction wrong by more than one projector pixel (judged where the
pixel centre sees a surface), the fraction of lit object and platform pixels
decoded, and the surface error: each method's coordinates are triangulated
with the rig calibration (:func:`scanner.geometry.triangulation.triangulate`), moved
into the object frame with the true pose and compared with the true mesh
(object pixels only), as a median in metres and as a fraction of the object's
bounding-box diagonal.

What is comparable with OpenCV: its wrapped phase is compared with the truth
after removing its constant phase offset and sign convention (fitted once
over the view). Its unwrapped phase comes from spatial (histogram) unwrapping,
which is relative: it is compared after removing one global offset fitted
over the view (the median difference), so "within 1 px" measures how much of
the view spatial unwrapping gets right at all; it cannot give absolute
projector coordinates, hence no surface error or ``wrong`` figure for it.
OpenCV's PSP band-pass filters each frame in the Fourier domain around the
strongest spectral peak outside a 5x5-bin DC window (keeping 21x21 bins);
where the scene's own shading outweighs the fringes that peak is not the
fringe frequency. So the same comparison is also made on a synthetic flat
scene (``*_flat``: fringes of period 8 px, slightly curved, over the whole
frame, random albedo, noise), where its assumptions hold.

``--robustness`` instead decodes the hard-surface cases of
``tests/scanner/decoding/test_robust_decoding.py`` at the chosen camera width: per case
and decoder (both rejecting saturated and mixed pixels), the pixels kept
relative to the easy scene and the fraction wrong by more than one projector
pixel.

Run from the project's environment::

    .venv/bin/python benchmarks/decoders.py [--runs 5] [--camera-width 1280] [--no-opencv]
    .venv/bin/python benchmarks/decoders.py --robustness [--camera-width 1280]

The last stdout line is one JSON object; progress goes to stderr. The OpenCV
peer venv is the one of ``benchmarks/gray_decode.py`` (created once, cached).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit_json, last_json_line, log, time_ms

CV_PERIODS = 128      # OpenCV SinusoidalPattern: periods over the projector width (8 px each at 1024)


# --------------------------------------------------------------------------------------
# OpenCV-contrib peer process (numpy + cv2 contrib only)
# --------------------------------------------------------------------------------------

def _cv_params(cv2, width: int, height: int):
    p = cv2.structured_light.SinusoidalPattern.Params()
    p.width, p.height, p.nbrOfPeriods = width, height, CV_PERIODS
    p.methodId, p.horizontal, p.setMarkers = 1, False, False      # PSP (3-step), fringes along x
    return p


def _worker(mode: str, folder: Path, width: int, height: int, runs: int) -> None:
    import cv2
    if mode == "patterns":
        sp = cv2.structured_light.SinusoidalPattern.create(_cv_params(cv2, width, height))
        ok, pats = sp.generate()
        if not ok:
            raise RuntimeError("SinusoidalPattern.generate() failed")
        np.save(folder / "cv_patterns.npy", np.stack([p if p.ndim == 2 else p[..., 0] for p in pats]))
        print(json.dumps({"opencv_version": cv2.__version__, "patterns": len(pats)}))
        return
    frames = [np.ascontiguousarray(f) for f in np.load(folder / f"{mode}_frames.npy")]
    cam_size = (frames[0].shape[1], frames[0].shape[0])
    # computePhaseMap walks params.width x params.height pixels of the images it is given: for
    # camera frames the parameters must hold the camera's size, not the projector's.
    sp = cv2.structured_light.SinusoidalPattern.create(_cv_params(cv2, *cam_size))

    def wrapped():
        return sp.computePhaseMap(frames)

    wmed, wruns, (phase, shadow) = time_ms(wrapped, runs=runs)
    umed, uruns, unwrapped = time_ms(lambda: sp.unwrapPhaseMap(phase, cam_size, shadowMask=shadow), runs=runs)
    np.save(folder / f"{mode}_wrapped.npy", phase)
    np.save(folder / f"{mode}_shadow.npy", shadow)
    np.save(folder / f"{mode}_unwrapped.npy", unwrapped)
    print(json.dumps({"opencv_version": cv2.__version__, "compute_phase_ms": wmed, "compute_phase_runs_ms": wruns,
                      "unwrap_ms": umed, "unwrap_runs_ms": uruns}))


def _run_worker(py: Path, *args: str) -> dict:
    r = subprocess.run([str(py), str(Path(__file__).resolve()), "--opencv-worker", *args],
                       check=False, stdout=subprocess.PIPE, stderr=None, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"OpenCV peer process failed (exit {r.returncode}) in {args[0]}")
    return last_json_line(r.stdout)


# --------------------------------------------------------------------------------------
# Project side
# --------------------------------------------------------------------------------------

def _capture(rig, images) -> np.ndarray:
    out = []
    for image in images:
        rig.projector.show(image)
        out.append(rig.camera.capture().image)
    return np.stack(out)


def _pixel_stats(px, py, valid, truth_xy, truth_lit) -> dict:
    tx, ty = truth_xy[..., 0], truth_xy[..., 1]
    judged = valid & np.isfinite(tx)
    ecol = np.abs(px - tx)[judged]
    emax = np.maximum(np.abs(px - tx), np.abs(py - ty))[judged]
    return {"column_error_px": {"median": float(np.median(ecol)), "p90": float(np.percentile(ecol, 90))},
            "max_axis_error_px": {"median": float(np.median(emax)), "p90": float(np.percentile(emax, 90))},
            "wrong_over_1px_percent": float(100 * (emax > 1.0).mean()),
            "decoded_fraction_of_lit": float((valid & truth_lit).sum() / max(1, truth_lit.sum())),
            "decoded_without_surface_pixels": int((valid & ~np.isfinite(tx)).sum()),
            "pixels": int(valid.sum())}


def _surface_stats(px, py, calibration, turntable_from_camera, object_mask, vertices, triangles) -> dict:
    from calibration import frames as fr
    from scanner.demo.evaluation import distances_to_mesh
    from scanner.geometry.triangulation import triangulate

    scan = triangulate(calibration.camera, calibration.projector, calibration.camera_from_projector,
                       np.asarray(px, np.float32), np.asarray(py, np.float32))
    sel = scan.valid & object_mask
    pts = fr.apply(turntable_from_camera, scan.points[sel].astype(np.float64))
    d = distances_to_mesh(pts, vertices, triangles)
    diag = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    return {"median_um": float(np.median(d) * 1e6), "p90_um": float(np.percentile(d, 90) * 1e6),
            "median_percent_of_diagonal": float(100 * np.median(d) / diag), "points": int(sel.sum()),
            "diagonal_m": diag}


def _align_phase(phase, truth_phase, valid):
    """(sign, offset) making ``sign * phase + offset`` closest to ``truth_phase`` (circular mean)."""
    best = None
    for sign in (1.0, -1.0):
        d = np.angle(np.exp(1j * (truth_phase[valid] - sign * phase[valid])))
        offset = float(np.angle(np.mean(np.exp(1j * d))))
        spread = float(np.median(np.abs(np.angle(np.exp(1j * (d - offset))))))
        if best is None or spread < best[2]:
            best = (sign, offset, spread)
    return best[0], best[1]


ROBUSTNESS_CASES = {
    "baseline": {},
    "ambient_0.3": {"ambient": 0.3},
    "dark_albedo_0.1": {"object_albedo": 0.1},
    "dark_albedo_0.1_ambient_0.3": {"object_albedo": 0.1, "ambient": 0.3},
    "black_albedo_0.02_ambient_0.3": {"object_albedo": 0.02, "ambient": 0.3},
    "black_albedo_0.02_ambient_0.3_3_exposures": {"object_albedo": 0.02, "ambient": 0.3,
                                                   "exposures_s": (0.02, 0.08, 0.32)},
    "overexposed_gain_2.5": {"camera_gain": 2.5},
    "overexposed_gain_2.5_2_exposures": {"camera_gain": 2.5, "exposures_s": (0.005, 0.02)},
    "glossy_specular_1.0": {"object_specular": 1.0},
    "glossy_specular_2.0_shininess_20": {"object_specular": 2.0, "object_shininess": 20.0},
    "interreflection_1.0": {"interreflection": 1.0},
    "interreflection_1.0_xor": {"interreflection": 1.0, "xor": True},
    "subsurface_1mm": {"object_subsurface_mm": 1.0},
    "subsurface_3mm": {"object_subsurface_mm": 3.0},
}


def _robustness(width: int, seed: int, cases: list[str] | None = None) -> dict:
    from drivers.registry import open_rig
    from scanner.decoding.graycode import GrayDecodeOptions, decode_gray_code, gray_code_sequence
    from scanner.decoding.phase_decode import PhaseDecodeOptions, decode_phase_shift
    from scanner.decoding.phase_shift import phase_shift_sequence
    from scanner.decoding.robust import merge_exposures

    gray_options = GrayDecodeOptions(saturation_level=250, min_neighbour_modulation_fraction=0.5)
    phase_options = PhaseDecodeOptions(min_neighbour_modulation_fraction=0.5)
    # XOR base stripes (2 ** (b + 1) projector px) at least ~6 camera pixels wide (the sim camera sees
    # ~1.1 camera px per projector px at 1280); the phase sequence's Gray bit 0 is already 8 px.
    xor_bits = {"gray": max(1, int(np.ceil(np.log2(max(1.0, 3 * 1280 / (1.1 * width)))))), "phase": None}
    xor_bits["phase"] = max(0, xor_bits["gray"] - 2)      # phase's Gray stripes are 4 px wide

    def view(method, case):
        case = dict(case)
        exposures = case.pop("exposures_s", None)
        xor = xor_bits[method] if case.pop("xor", False) else None
        rig = open_rig("sim", camera_width=width, seed=seed, **case)
        with rig:
            w, h = rig.projector.resolution
            seq = gray_code_sequence(w, h, xor_base_bit=xor) if method == "gray" else \
                phase_shift_sequence(w, h, xor_base_bit=xor)
            stacks = []
            for e in exposures or (None,):
                if e is not None:
                    rig.camera.exposure_s = e
                stacks.append(_capture(rig, seq.images()))
            xy, _ = rig.ground_truth.projector_coordinates()
        saturated = None
        frames = stacks[0]
        if exposures:
            merged = merge_exposures(stacks, exposures)
            frames, saturated = merged.frames, merged.saturated
        if method == "gray":
            d = decode_gray_code(frames, seq, options=gray_options)
            px, py, valid = d.column.astype(np.float32), d.row.astype(np.float32), d.column_valid & d.row_valid
        else:
            d = decode_phase_shift(frames, seq, options=phase_options)
            px, py, valid = d.column, d.row, d.column_valid & d.row_valid
        if saturated is not None:
            valid &= ~saturated
        judged = valid & np.isfinite(xy[..., 0])
        err = np.maximum(np.abs(px - xy[..., 0]), np.abs(py - xy[..., 1]))
        return int(valid.sum()), float((err[judged] > 1.0).mean())

    out: dict = {"camera_width": width, "xor_base_bit": xor_bits, "cases": {}}
    base = {}
    for name, case in ROBUSTNESS_CASES.items():
        if cases and name not in cases and name != "baseline":
            continue
        entry = {}
        for method in ("gray", "phase"):
            n, wrong = view(method, case)
            base.setdefault(method, n)
            entry[method] = {"kept_of_baseline": n / base[method], "wrong_over_1px_percent": 100 * wrong,
                             "pixels": n}
        out["cases"][name] = entry
        log(f"{name}: " + ", ".join(f"{m} kept {e['kept_of_baseline']:.3f} wrong {e['wrong_over_1px_percent']:.2f}%"
                                   for m, e in entry.items()))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--camera-width", type=int, default=1280)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-opencv", action="store_true", help="skip the OpenCV-contrib comparison")
    ap.add_argument("--robustness", action="store_true", help="decode the hard-surface cases instead")
    ap.add_argument("--cases", nargs="*", default=None, help="with --robustness: only these cases (and the baseline)")
    ap.add_argument("--venv", type=Path, default=None, help="peer venv (default: that of gray_decode.py)")
    ap.add_argument("--opencv-worker", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.opencv_worker:
        mode, folder, w, h, runs = args.opencv_worker
        _worker(mode, Path(folder), int(w), int(h), int(runs))
        return 0
    if args.robustness:
        unknown = sorted(set(args.cases or ()) - set(ROBUSTNESS_CASES))
        if unknown:
            ap.error(f"unknown case(s) {', '.join(unknown)}; cases: {', '.join(ROBUSTNESS_CASES)}")
        emit_json(_robustness(args.camera_width, args.seed, args.cases))
        return 0

    import cv2

    from calibration import frames as fr
    from drivers.registry import open_rig
    from scanner.decoding.graycode import decode_gray_code, gray_code_sequence
    from scanner.decoding.phase_decode import decode_phase_shift, wrapped_phase
    from scanner.decoding.phase_shift import phase_shift_sequence
    from scanner.decoding.stripe_subpixel import refine_stripes

    result: dict = {"camera_width": args.camera_width, "runs": args.runs, "methods": {},
                    "numpy_version": np.__version__, "opencv_version": cv2.__version__,
                    "cv2_threads": cv2.getNumThreads(), "cpu_count": os.cpu_count()}
    rig = open_rig("sim", camera_width=args.camera_width, seed=args.seed)
    with tempfile.TemporaryDirectory(prefix="scanner-bench-") as tmp:
        tmp = Path(tmp)
        peer = cv_patterns = None
        error = None
        if not args.no_opencv:
            try:
                from gray_decode import DEFAULT_VENV, ensure_peer_env
                peer, reqs = ensure_peer_env(args.venv or Path(os.environ.get("SCANNER_BENCH_OPENCV_VENV",
                                                                               DEFAULT_VENV)))
                w, h = 1024, 768
                info = _run_worker(peer, "patterns", str(tmp), str(w), str(h), "1")
                cv_patterns = np.load(tmp / "cv_patterns.npy")
                result["opencv_env"] = {"requirements": reqs, "opencv_version": info["opencv_version"]}
            except Exception as exc:  # noqa: BLE001  (no network, pip failure, broken peer)
                error = f"OpenCV-contrib peer unavailable: {exc}"
                log("ERROR: " + error)
        with rig:
            pw, ph = rig.projector.resolution
            sequences = {"gray": gray_code_sequence(pw, ph), "phase_gray": phase_shift_sequence(pw, ph),
                         "phase_temporal": phase_shift_sequence(pw, ph, unwrapping="temporal")}
            t0 = time.perf_counter()
            captured = {k: _capture(rig, s.images()) for k, s in sequences.items()}
            if cv_patterns is not None:
                captured["cv"] = _capture(rig, list(cv_patterns))
            log(f"captured {sum(len(v) for v in captured.values())} frames in {time.perf_counter() - t0:.1f} s")
            truth_xy, truth_lit = rig.ground_truth.projector_coordinates()
            object_mask = rig.ground_truth.object_mask()
            vertices, triangles = rig.ground_truth.object_mesh()
            tt_from_cam = fr.invert(rig.ground_truth.camera_from_turntable())
            calibration = rig.calibration
        result["camera"] = f"{captured['gray'].shape[2]}x{captured['gray'].shape[1]}"
        result["projector"] = f"{pw}x{ph}"

        gseq = sequences["gray"]
        gray_frames = captured["gray"]

        def gray_sub():
            d = decode_gray_code(gray_frames, gseq)
            return (d, refine_stripes(d.column, d.column_valid, gray_frames, gseq, axis="col")[0],
                    refine_stripes(d.row, d.row_valid, gray_frames, gseq, axis="row")[0])

        timed = {
            "gray_integer": lambda: decode_gray_code(gray_frames, gseq),
            "gray_subpixel": gray_sub,
            "phase_gray": lambda: decode_phase_shift(captured["phase_gray"], sequences["phase_gray"]),
            "phase_temporal": lambda: decode_phase_shift(captured["phase_temporal"], sequences["phase_temporal"]),
        }
        frame_counts = {"gray_integer": len(gseq), "gray_subpixel": len(gseq),
                        "phase_gray": len(sequences["phase_gray"]),
                        "phase_temporal": len(sequences["phase_temporal"])}
        for name, fn in timed.items():
            med, runs, out = time_ms(fn, runs=args.runs)
            if name == "gray_integer":
                px, py = out.column.astype(np.float32), out.row.astype(np.float32)
                valid = out.column_valid & out.row_valid
            elif name == "gray_subpixel":
                d, px, py = out
                valid = d.column_valid & d.row_valid
            else:
                px, py, valid = out.column, out.row, out.column_valid & out.row_valid
            px = np.where(valid, px, np.nan).astype(np.float32)
            py = np.where(valid, py, np.nan).astype(np.float32)
            entry = {"frames": frame_counts[name], "decode_ms": med, "decode_runs_ms": runs}
            entry.update(_pixel_stats(px, py, valid, truth_xy, truth_lit))
            entry["surface_error"] = _surface_stats(px, py, calibration, tt_from_cam, object_mask, vertices, triangles)
            result["methods"][name] = entry
            log(f"{name}: {med:.1f} ms, column error median {entry['column_error_px']['median']:.4f} px, "
                f"surface median {entry['surface_error']['median_um']:.1f} um")
        gi = result["methods"]["gray_integer"]["surface_error"]["median_um"]
        gs = result["methods"]["gray_subpixel"]["surface_error"]["median_um"]
        for name in ("phase_gray", "phase_temporal"):
            s = result["methods"][name]["surface_error"]["median_um"]
            result["methods"][name]["surface_error_ratio_to_gray_integer"] = s / gi
            result["methods"][name]["surface_error_ratio_to_gray_subpixel"] = s / gs

        if "cv" in captured:
            cv_frames = captured["cv"]
            np.save(tmp / "scene_frames.npy", cv_frames)
            flat_frames, flat_xy = _flat_scene(cv_frames.shape[1:], args.seed)
            np.save(tmp / "flat_frames.npy", flat_frames)
            try:
                cv = _run_worker(peer, "scene", str(tmp), "0", "0", str(args.runs))
                cv_flat = _run_worker(peer, "flat", str(tmp), "0", "0", str(args.runs))
            except Exception as exc:  # noqa: BLE001  (the peer process failed: reported in the JSON)
                error = str(exc)
                log("ERROR: " + error)
            else:
                for suffix, mode, frames3, xy, info in (("", "scene", cv_frames, truth_xy, cv),
                                                         ("_flat", "flat", flat_frames, flat_xy, cv_flat)):
                    result["methods"][f"opencv_sinusoidal{suffix}"] = _opencv_entry(info, tmp, mode, xy, pw)
                    med, runs, (ours_phase, ours_mod) = time_ms(lambda f=frames3: wrapped_phase(list(f)),
                                                                runs=args.runs)
                    white_range = np.ptp(frames3.astype(np.int16), axis=0)
                    ours_valid = (ours_mod >= 2.0) & (white_range > 12) & np.isfinite(xy[..., 0])
                    result["methods"][f"ours_three_step{suffix}"] = dict(
                        {"frames": 3, "decode_ms": med, "decode_runs_ms": runs},
                        **_wrapped_stats(ours_phase, ours_valid, xy, pw))
    if error is not None:
        result["error"] = error
    emit_json(result)
    return 1 if error is not None else 0


def _wrapped_stats(phase, valid, truth_xy, width) -> dict:
    period = width / CV_PERIODS
    truth_phase = 2 * np.pi * truth_xy[..., 0] / period
    sign, offset = _align_phase(phase, truth_phase, valid)
    err = np.abs(np.angle(np.exp(1j * (truth_phase - sign * phase - offset))))[valid] * period / (2 * np.pi)
    return {"wrapped_column_error_px": {"median": float(np.median(err)), "p90": float(np.percentile(err, 90))},
            "pixels": int(valid.sum())}


def _flat_scene(shape: tuple[int, int], seed: int) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's three PSP patterns (period 8 px) seen over a whole flat frame; frames and true (x, y)."""
    h, w = shape
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    x = 0.9 * xs + 2e-5 * (ys - h / 2) ** 2 + 12.0          # projector column seen by each camera pixel
    albedo = 0.5 + 0.4 * rng.random((h, w))
    period = 1024 / CV_PERIODS
    frames = np.stack([np.clip(np.rint(albedo * (100 + 90 * np.sin(2 * np.pi * x / period + k * 2 * np.pi / 3))
                                       + rng.normal(0, 1.0, (h, w))), 0, 255).astype(np.uint8) for k in range(3)])
    return frames, np.dstack([x, ys * 0.9])


def _opencv_entry(cv: dict, tmp: Path, mode: str, truth_xy, width: int) -> dict:
    phase = np.load(tmp / f"{mode}_wrapped.npy").astype(np.float64)
    shadow = np.load(tmp / f"{mode}_shadow.npy") > 0
    unwrapped = np.load(tmp / f"{mode}_unwrapped.npy").astype(np.float64)
    valid = shadow & np.isfinite(truth_xy[..., 0])
    entry = {"frames": 3, "decode_ms": cv["compute_phase_ms"] + cv["unwrap_ms"],
             "compute_phase_ms": cv["compute_phase_ms"], "unwrap_ms": cv["unwrap_ms"],
             "opencv_version": cv["opencv_version"]}
    entry.update(_wrapped_stats(phase, valid, truth_xy, width))
    period = width / CV_PERIODS
    truth_phase = 2 * np.pi * truth_xy[..., 0] / period
    sign, _ = _align_phase(phase, truth_phase, valid)
    x = sign * unwrapped * period / (2 * np.pi)
    ok = valid & np.isfinite(x)
    offset = float(np.median((truth_xy[..., 0] - x)[ok]))
    err = np.abs(x + offset - truth_xy[..., 0])[ok]
    entry["unwrapped_within_1px_after_global_offset"] = float((err <= 1.0).mean())
    entry["unwrapping"] = "spatial (relative); compared after one global offset, so no absolute coordinates"
    return entry


if __name__ == "__main__":
    sys.exit(main())
