"""Benchmark: our Gray-code decoder against OpenCV contrib's GrayCodePattern.

Scenario: a 1280x1024 camera watching a 1024x768 projector; column and row
Gray codes, each pattern followed by its inverse, plus a white and a black
frame (42 frames). The camera images are rendered: each projector pattern is
resampled into the camera through a mild perspective warp, defocused, lit
onto a surface of varying albedo with ambient light and vignetting, and
captured with shot and read noise as uint8.

OpenCV contrib (``opencv-contrib-python-headless``) cannot share an
environment with ``opencv-python-headless``, so this script creates (once,
cached) a separate venv for it and runs the OpenCV half there as a
subprocess on the same images, timing inside that process.

Run from the project's environment::

    .venv/bin/python benchmarks/gray_decode.py [--runs 5]

The last line on stdout is one JSON object (see benchmarks/README.md);
progress goes to stderr. The same file is also the peer process
(``--opencv-worker ...``), which only needs numpy and cv2 (contrib).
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

CAMERA = (1280, 1024)      # width, height
PROJECTOR = (1024, 768)    # width, height
DEFAULT_VENV = Path.home() / ".cache" / "scanner-bench" / "opencv-contrib-venv"
DEFAULT_OPENCV_PIN = "5.1.0.95"   # used when the project's own OpenCV version is unknown
MARKER = "scanner-bench.json"


# --------------------------------------------------------------------------------------
# OpenCV-contrib peer process (runs in the peer venv: numpy + cv2 contrib only)
# --------------------------------------------------------------------------------------

def _worker_patterns(out_dir: Path, width: int, height: int) -> None:
    """Save OpenCV's own generated sequence: 2*(col bits + row bits) patterns, black, white."""
    import cv2
    g = cv2.structured_light.GrayCodePattern.create(width, height)
    ok, pats = g.generate()
    if not ok:
        raise RuntimeError("GrayCodePattern.generate() failed")
    grey = [p if p.ndim == 2 else cv2.cvtColor(p, cv2.COLOR_BGR2GRAY) for p in pats]
    shape = (height, width)
    black, white = g.getImagesForShadowMasks(np.zeros(shape, np.uint8), np.zeros(shape, np.uint8))
    black = black if black.ndim == 2 else cv2.cvtColor(black, cv2.COLOR_BGR2GRAY)
    white = white if white.ndim == 2 else cv2.cvtColor(white, cv2.COLOR_BGR2GRAY)
    np.save(out_dir / "opencv_patterns.npy", np.stack(grey))
    np.save(out_dir / "opencv_black_white.npy", np.stack([black, white]))
    print(json.dumps({"opencv_version": cv2.__version__, "patterns": len(grey),
                      "pattern_images": int(g.getNumberOfPatternImages())}))


def _worker_decode(in_dir: Path, width: int, height: int, runs: int, stereo_runs: int) -> None:
    """Decode the camera frames with GrayCodePattern, timing inside this process."""
    import cv2
    pats_arr = np.load(in_dir / "cam_opencv_patterns.npy")
    bw = np.load(in_dir / "cam_opencv_black_white.npy")
    pats = [np.ascontiguousarray(p) for p in pats_arr]   # list of (H, W) uint8, OpenCV's order
    black, white = np.ascontiguousarray(bw[0]), np.ascontiguousarray(bw[1])
    g = cv2.structured_light.GrayCodePattern.create(width, height)
    # Defaults of the implementation (3DUNDERWORLD): black threshold 40, white threshold 5.
    dark_threshold, light_threshold = 40, 5
    g.setBlackThreshold(dark_threshold)
    g.setWhiteThreshold(light_threshold)
    get = g.getProjPixel

    def decode_per_pixel():
        # What GrayCodePattern.decode() does per camera before its stereo step:
        # a shadow mask (white - black > black threshold), then getProjPixel on every
        # unshadowed pixel; an error return marks the pixel invalid.
        mask = (white.astype(np.int16) - black.astype(np.int16)) > dark_threshold
        ys, xs = np.nonzero(mask)
        res = [get(pats, x, y) for x, y in zip(xs.tolist(), ys.tolist())]
        n = len(res)
        err = np.fromiter((r[0] for r in res), bool, n)
        pp = np.array([r[1] for r in res], np.int32).reshape(n, 2)
        col = np.full(white.shape, -1, np.int32)
        row = np.full(white.shape, -1, np.int32)
        ok = ~err
        col[ys[ok], xs[ok]] = pp[ok, 0]
        row[ys[ok], xs[ok]] = pp[ok, 1]
        return col, row, int(mask.sum())

    print(f"[opencv-peer] cv2 {cv2.__version__}, threads {cv2.getNumThreads()}; "
          f"getProjPixel loop: warm-up + {runs} runs", file=sys.stderr, flush=True)
    med, times, (col, row, lit) = time_ms(decode_per_pixel, runs=runs, warmup=1)
    np.save(in_dir / "opencv_col.npy", col)
    np.save(in_dir / "opencv_row.npy", row)
    out = {"opencv_version": cv2.__version__, "opencv_threads": cv2.getNumThreads(),
           "opencv_ms": med, "opencv_runs_ms": times, "opencv_shadow_mask_pixels": lit,
           "opencv_thresholds": {"black": dark_threshold, "white": light_threshold}}

    if stereo_runs > 0:
        # Reference only: the C++ decode() (stereo only; one view crashes it) with the same
        # view given as both cameras. It runs getProjPixel in C++ on both views' lit pixels,
        # then builds a disparity map over projector pixels.
        print(f"[opencv-peer] C++ stereo decode() reference: warm-up + {stereo_runs} runs",
              file=sys.stderr, flush=True)
        smed, stimes, _ = time_ms(lambda: g.decode([pats, pats], None, [black, black], [white, white]),
                                  runs=stereo_runs, warmup=1)
        # The same call with every pixel shadowed (white = black): its fixed cost (allocation and
        # the disparity pass over projector pixels), to estimate the C++ per-view decoding time.
        emed, _, _ = time_ms(lambda: g.decode([pats, pats], None, [black, black], [black, black]),
                             runs=stereo_runs, warmup=1)
        out["opencv_cpp_stereo_decode_ms"] = smed
        out["opencv_cpp_stereo_decode_runs_ms"] = stimes
        out["opencv_cpp_stereo_decode_all_shadowed_ms"] = emed
        out["opencv_cpp_per_view_estimate_ms"] = max(0.0, (smed - emed) / 2)
    print(json.dumps(out))


# --------------------------------------------------------------------------------------
# Peer environment
# --------------------------------------------------------------------------------------

def _dist_version(name: str) -> str | None:
    try:
        from importlib.metadata import version
        return version(name)
    except Exception:
        return None


def _peer_python(venv: Path) -> Path:
    return venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def _peer_works(py: Path) -> bool:
    if not py.exists():
        return False
    r = subprocess.run([str(py), "-c", "import numpy, cv2; cv2.structured_light.GrayCodePattern.create(8, 8)"],
                       capture_output=True, text=True)
    return r.returncode == 0


def ensure_peer_env(venv: Path) -> tuple[Path, list[str]]:
    """A cached venv with numpy and opencv-contrib-python-headless; created if missing.

    Versions are pinned to the project's own numpy and OpenCV (same OpenCV build
    on both sides), overridable with SCANNER_BENCH_NUMPY / SCANNER_BENCH_OPENCV.
    """
    np_pin = os.environ.get("SCANNER_BENCH_NUMPY") or _dist_version("numpy") or np.__version__
    cv_pin = (os.environ.get("SCANNER_BENCH_OPENCV") or _dist_version("opencv-python-headless")
              or _dist_version("opencv-python") or DEFAULT_OPENCV_PIN)
    wanted = [f"numpy=={np_pin}", f"opencv-contrib-python-headless=={cv_pin}"]
    py = _peer_python(venv)
    marker = venv / MARKER
    if marker.exists() and _peer_works(py):
        try:
            reqs = json.loads(marker.read_text()).get("requirements")
        except (OSError, ValueError):
            reqs = None
        if reqs:
            log(f"using cached OpenCV-contrib env {venv} ({', '.join(reqs)})")
            return py, reqs
    log(f"creating OpenCV-contrib env {venv} (once; cached for later runs)")
    venv.parent.mkdir(parents=True, exist_ok=True)
    r = subprocess.run([sys.executable, "-m", "venv", "--clear", str(venv)], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"python -m venv {venv} failed: {r.stderr.strip()[-800:]}")
    fallback = ["numpy", "opencv-contrib-python-headless>=4.8"]
    errors = []
    for reqs in (wanted, fallback):
        log("pip install " + " ".join(reqs))
        r = subprocess.run([str(py), "-m", "pip", "install", "--disable-pip-version-check", "-q", *reqs],
                           capture_output=True, text=True, timeout=1800)
        if r.returncode == 0 and _peer_works(py):
            marker.write_text(json.dumps({"requirements": reqs, "created": time.strftime("%Y-%m-%dT%H:%M:%S")}))
            return py, reqs
        errors.append(f"pip install {' '.join(reqs)}: {(r.stderr or r.stdout).strip()[-800:]}")
    raise RuntimeError("could not install OpenCV contrib into the peer env (is PyPI reachable?)\n"
                       + "\n".join(errors))


def run_worker(py: Path, *args: str) -> dict:
    r = subprocess.run([str(py), str(Path(__file__).resolve()), "--opencv-worker", *args],
                       stdout=subprocess.PIPE, stderr=None, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"OpenCV peer process failed (exit {r.returncode}) in {' '.join(args[:1])}")
    return last_json_line(r.stdout)


# --------------------------------------------------------------------------------------
# Scene rendering (project environment)
# --------------------------------------------------------------------------------------

class Scene:
    """Fixed geometry and surface; renders projector images into camera frames."""

    def __init__(self, camera=CAMERA, projector=PROJECTOR, seed: int = 1):
        import cv2
        self.cv2 = cv2
        cw, ch = camera
        pw, ph = projector
        self.camera, self.projector, self.seed = camera, projector, seed
        # Projector corners land on a keystoned quad covering most of the camera view
        # (about 1.1 camera pixels per projector pixel, slight perspective).
        proj_corners = np.float32([[-0.5, -0.5], [pw - 0.5, -0.5], [pw - 0.5, ph - 0.5], [-0.5, ph - 0.5]])
        quad = np.float32([[0.075 * cw, 0.085 * ch], [0.945 * cw, 0.045 * ch],
                           [0.965 * cw, 0.955 * ch], [0.045 * cw, 0.925 * ch]])
        self.H_p2c = cv2.getPerspectiveTransform(proj_corners, quad)
        rng = np.random.default_rng(seed)
        yy, xx = np.mgrid[0:ch, 0:cw].astype(np.float32)
        # Albedo: smooth variation in [0.35, 1], fine texture, and a dark patch (too dark for
        # OpenCV's default shadow threshold, still decodable for ours).
        coarse = rng.random((ch // 96 + 2, cw // 96 + 2)).astype(np.float32)
        albedo = 0.35 + 0.65 * cv2.resize(coarse, (cw, ch), interpolation=cv2.INTER_CUBIC).clip(0, 1)
        albedo *= 1.0 + 0.06 * cv2.GaussianBlur(rng.standard_normal((ch, cw)).astype(np.float32), (0, 0), 1.5)
        r2 = ((xx - 0.68 * cw) / (0.09 * cw)) ** 2 + ((yy - 0.62 * ch) / (0.11 * ch)) ** 2
        albedo = np.where(r2 < 1.0, 0.12 * albedo, albedo)
        vignetting = 1.0 - 0.35 * (((xx - cw / 2) / cw) ** 2 + ((yy - ch / 2) / ch) ** 2) * 2.0
        self.gain = (215.0 * albedo * vignetting).astype(np.float32)
        self.ambient = (8.0 + 18.0 * xx / cw + 6.0 * yy / ch).astype(np.float32)
        self.read_sigma, self.shot = 1.6, 0.03   # noise variance = read^2 + shot * signal
        self.blur_sigma = 0.8                    # projector defocus, in camera pixels
        # Ground truth: projector column/row of each camera pixel centre.
        H_c2p = np.linalg.inv(self.H_p2c)
        pts = np.stack([xx, yy, np.ones_like(xx)], -1) @ H_c2p.T
        px, py = pts[..., 0] / pts[..., 2], pts[..., 1] / pts[..., 2]
        inside = (px >= -0.5) & (px < pw - 0.5) & (py >= -0.5) & (py < ph - 0.5)
        self.true_col = np.where(inside, np.floor(px + 0.5), -1).astype(np.int32)
        self.true_row = np.where(inside, np.floor(py + 0.5), -1).astype(np.int32)

    def render(self, pattern: np.ndarray, index: int) -> np.ndarray:
        cv2 = self.cv2
        cw, ch = self.camera
        light = cv2.warpPerspective(pattern.astype(np.float32) * (1.0 / 255.0), self.H_p2c, (cw, ch),
                                    flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        light = cv2.GaussianBlur(light, (0, 0), self.blur_sigma)
        signal = self.ambient + self.gain * light
        rng = np.random.default_rng((self.seed, index))
        noise = rng.standard_normal((ch, cw), dtype=np.float32)
        img = signal + noise * np.sqrt(self.read_sigma ** 2 + self.shot * signal)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)

    def render_all(self, patterns, first_index: int = 0) -> np.ndarray:
        return np.stack([self.render(p, first_index + i) for i, p in enumerate(patterns)])


# --------------------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5, help="timed runs per measurement (median reported)")
    ap.add_argument("--opencv-runs", type=int, default=None, help="timed runs of the OpenCV loop (default --runs)")
    ap.add_argument("--stereo-runs", type=int, default=3,
                    help="timed runs of OpenCV's C++ stereo decode() reference (0 to skip)")
    ap.add_argument("--venv", type=Path, default=Path(os.environ.get("SCANNER_BENCH_OPENCV_VENV", DEFAULT_VENV)),
                    help="peer venv for opencv-contrib (env SCANNER_BENCH_OPENCV_VENV)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--opencv-worker", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    if args.opencv_worker:
        mode, rest = args.opencv_worker[0], args.opencv_worker[1:]
        if mode == "patterns":
            _worker_patterns(Path(rest[0]), int(rest[1]), int(rest[2]))
        elif mode == "decode":
            _worker_decode(Path(rest[0]), int(rest[1]), int(rest[2]), int(rest[3]), int(rest[4]))
        else:
            raise SystemExit(f"unknown worker mode {mode}")
        return 0

    import cv2

    from scanner.decoding.graycode import decode_gray_code, gray_code_sequence

    runs = args.runs
    opencv_runs = args.opencv_runs or runs
    pw, ph = PROJECTOR
    result: dict = {"ours_ms": None, "opencv_cpp_ms_per_view": None, "speedup_vs_opencv_cpp": None,
                    "floor_ms": None, "ratio_to_floor": None,
                    "opencv_ms": None, "speedup_vs_opencv": None, "runs": runs,
                    "camera": f"{CAMERA[0]}x{CAMERA[1]}", "projector": f"{pw}x{ph}"}
    error = None
    with tempfile.TemporaryDirectory(prefix="scanner-bench-") as tmp:
        tmp = Path(tmp)
        peer = None
        try:
            peer, reqs = ensure_peer_env(args.venv)
            result["opencv_env"] = {"path": str(args.venv), "requirements": reqs}
            info = run_worker(peer, "patterns", str(tmp), str(pw), str(ph))
            result["opencv_version"] = info["opencv_version"]
        except Exception as exc:  # no network, pip failure, broken peer
            error = f"OpenCV-contrib peer unavailable: {exc}"
            log("ERROR: " + error)

        seq = gray_code_sequence(pw, ph)
        ours_pats = seq.images()
        log(f"rendering {len(seq)} camera frames {CAMERA[0]}x{CAMERA[1]} of a {pw}x{ph} projector")
        t0 = time.perf_counter()
        scene = Scene(seed=args.seed)
        frames = scene.render_all(ours_pats)
        log(f"rendered in {time.perf_counter() - t0:.1f} s")

        # OpenCV's own sequence, as camera images of the same scene: where an OpenCV pattern
        # is the same projector image as one of ours, it is the same capture (same frame).
        if peer is not None:
            cv_pats = np.load(tmp / "opencv_patterns.npy")
            cv_bw = np.load(tmp / "opencv_black_white.npy")
            lookup = {p.tobytes(): i for i, p in enumerate(ours_pats)}
            idx = [lookup.get(p.tobytes()) for p in list(cv_pats) + list(cv_bw)]
            if all(i is not None for i in idx):
                cam_cv = frames[idx]
                result["frames_shared"] = ("identical: OpenCV's generated patterns are a permutation of ours, "
                                           "so both decoders get the very same camera frames")
            else:
                cam_cv = scene.render_all(list(cv_pats) + list(cv_bw), first_index=len(seq))
                result["frames_shared"] = ("rendered separately: OpenCV's patterns differ from ours; same scene, "
                                           "warp, albedo and noise model")
            np.save(tmp / "cam_opencv_patterns.npy", cam_cv[:-2])
            np.save(tmp / "cam_opencv_black_white.npy", cam_cv[-2:])
            result["opencv_pattern_order"] = ("OpenCV generate(): column bits MSB first then row bits, each "
                                              "pattern followed by its inverse; black/white passed separately")

        log(f"timing our decoder: warm-up + {runs} runs (cv2 threads {cv2.getNumThreads()})")
        ours_ms, ours_runs, dec = time_ms(lambda: decode_gray_code(frames, seq), runs=runs)
        nthreads = cv2.getNumThreads()
        cv2.setNumThreads(1)
        ours_1t_ms, _, _ = time_ms(lambda: decode_gray_code(frames, seq), runs=runs)
        cv2.setNumThreads(nthreads)
        log(f"ours: {ours_ms:.1f} ms median ({ours_1t_ms:.1f} ms single-threaded)")

        buf = np.empty_like(frames)
        floor_ms, floor_runs, _ = time_ms(lambda: np.copyto(buf, frames), runs=max(runs, 5))
        log(f"floor (copy of {frames.nbytes / 1e6:.1f} MB): {floor_ms:.2f} ms median")
        # Also from interleaved pairs (one decode, then one copy: both see the same moment's load, but
        # each decode starts cold, after the copy has flushed the caches).
        pairs = [(time_ms(lambda: decode_gray_code(frames, seq), runs=1, warmup=0)[0],
                  time_ms(lambda: np.copyto(buf, frames), runs=1, warmup=0)[0]) for _ in range(max(runs, 5))]
        ratio = float(np.median([d / c for d, c in pairs]))
        log(f"ratio to the floor {ours_ms / floor_ms:.2f} (medians); {ratio:.2f} as the median of "
            f"{len(pairs)} interleaved cold pairs")
        result.update({"ours_ms": ours_ms, "floor_ms": floor_ms, "ratio_to_floor": ours_ms / floor_ms,
                       "ratio_to_floor_interleaved": ratio, "ratio_pairs_ms": pairs,
                       "ours_single_thread_ms": ours_1t_ms, "ours_threads": nthreads,
                       "ours_runs_ms": ours_runs, "floor_runs_ms": floor_runs,
                       "frames": int(frames.shape[0]), "frame_bytes_total": int(frames.nbytes),
                       "numpy_version": np.__version__, "project_opencv_version": cv2.__version__})

        def accuracy(col, row, valid):
            truth = valid & (scene.true_col >= 0)
            n = int(truth.sum())
            if n == 0:
                return None
            good = (np.abs(col - scene.true_col) <= 1) & (np.abs(row - scene.true_row) <= 1)
            return float((good & truth).sum() / n)

        ours_valid = dec.column_valid & dec.row_valid
        result["ours_valid_fraction"] = float(ours_valid.mean())
        result["ours_within_1px_of_truth"] = accuracy(dec.column, dec.row, ours_valid)

        if peer is not None and error is None:
            try:
                log(f"timing OpenCV GrayCodePattern in {peer}")
                cv = run_worker(peer, "decode", str(tmp), str(pw), str(ph), str(opencv_runs), str(args.stereo_runs))
                cv_col, cv_row = np.load(tmp / "opencv_col.npy"), np.load(tmp / "opencv_row.npy")
            except Exception as exc:
                error = str(exc)
                log("ERROR: " + error)
            else:
                result["opencv_ms"] = cv["opencv_ms"]
                result["speedup_vs_opencv"] = cv["opencv_ms"] / ours_ms
                result["opencv_timed"] = ("Python loop calling GrayCodePattern.getProjPixel(patternImages, x, y) "
                                          "on every camera pixel of the shadow mask (white - black > black "
                                          "threshold), incl. the mask and filling the col/row maps; decode() "
                                          "is stereo-only (one view segfaults), so this is how one gets projector "
                                          "coordinates from it in Python")
                for k in ("opencv_runs_ms", "opencv_threads", "opencv_thresholds", "opencv_shadow_mask_pixels",
                          "opencv_cpp_stereo_decode_ms", "opencv_cpp_stereo_decode_runs_ms",
                          "opencv_cpp_stereo_decode_all_shadowed_ms", "opencv_cpp_per_view_estimate_ms"):
                    if k in cv:
                        result[k] = cv[k]
                if "opencv_cpp_stereo_decode_ms" in cv:
                    # The headline: OpenCV's C++ decoder per view (its stereo decode() decodes two views).
                    result["opencv_cpp_ms_per_view"] = cv["opencv_cpp_stereo_decode_ms"] / 2
                    result["speedup_vs_opencv_cpp"] = result["opencv_cpp_ms_per_view"] / ours_ms
                    result["opencv_cpp_stereo_decode_note"] = (
                        "reference only: C++ decode() given the same view as both cameras (C++ getProjPixel on "
                        "both views' lit pixels plus the disparity map, no Python per-pixel overhead); "
                        "per_view_estimate = (that - same call with every pixel shadowed) / 2")
                    result["speedup_vs_opencv_cpp_per_view_estimate"] = (
                        cv["opencv_cpp_per_view_estimate_ms"] / ours_ms)
                cv_valid = (cv_col >= 0) & (cv_row >= 0)
                both = ours_valid & cv_valid
                nb = int(both.sum())
                same = (dec.column == cv_col) & (dec.row == cv_row)
                result.update({
                    "opencv_valid_fraction": float(cv_valid.mean()),
                    "both_valid_fraction": float(both.mean()),
                    "agreement": float((same & both).sum() / nb) if nb else None,
                    "agreement_column": float(((dec.column == cv_col) & both).sum() / nb) if nb else None,
                    "agreement_row": float(((dec.row == cv_row) & both).sum() / nb) if nb else None,
                    "opencv_within_1px_of_truth": accuracy(cv_col, cv_row, cv_valid),
                })
                if result.get("speedup_vs_opencv_cpp") is not None:
                    log(f"OpenCV C++ decode(): {result['opencv_cpp_ms_per_view']:.1f} ms per view; ours is "
                        f"{result['speedup_vs_opencv_cpp']:.1f}x faster")
                log(f"OpenCV: {cv['opencv_ms']:.0f} ms median; speedup {result['speedup_vs_opencv']:.1f}x; "
                    f"agreement {result['agreement']:.4f} on {nb} pixels valid for both")

    if error is not None:
        result["error"] = error
        emit_json(result)
        log("FAILED: the OpenCV half could not run; see 'error' above. "
            "The peer env needs PyPI (pip install numpy opencv-contrib-python-headless).")
        return 1
    emit_json(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
