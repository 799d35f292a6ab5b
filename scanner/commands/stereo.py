"""``scanner stereo LEFT RIGHT --max-disp N --out DISP.pfm``: match one stereo pair.

Writes the left disparity map as a Middlebury PFM (rows bottom to top, ``inf`` unknown) and a
colour preview with a colour bar (``DISP.png``), and prints one line: the share of pixels
matched and the time. With ``--calibration RIG.json`` (a rig calibration with a stereo pair)
the raw pair is rectified first, and ``--out X.ply`` writes the range scan instead (points
and normals in metres, in the left camera's frame). Start-up stays light (the matchers and
their dependencies are imported only once the arguments are checked): the whole process is
what users time.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from calibration.errors import ScannerError
from scanner.commands.args import int_at_least, name_values

NAME = "stereo"
MATCHERS = ("sgm", "block", "dp", "graphcut", "sgbm")   # scanner.stereo.MATCHERS (not imported here)


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("stereo", help="match a stereo pair: a disparity map (PFM) or a range scan (PLY)",
                       description="Match a rectified stereo pair (or a raw one with --calibration) into a "
                                   "disparity map: DISP.pfm (Middlebury PFM) and DISP.png (preview).")
    p.add_argument("left", type=Path, help="left image (the reference)")
    p.add_argument("right", type=Path, help="right image")
    p.add_argument("--max-disp", type=int, required=True, help="largest disparity searched + 1 (exclusive)")
    p.add_argument("--min-disp", type=int, default=0, help="smallest disparity searched (default 0)")
    p.add_argument("--method", choices=MATCHERS, default="sgm", help="matcher (default sgm)")
    p.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                   help="an option of the matcher, e.g. p2=120 or census_window=7x9 (repeatable)")
    p.add_argument("--calibration", type=Path, default=None,
                   help="rig calibration with a stereo pair: rectify the raw pair first (needed for --out X.ply)")
    p.add_argument("--scale", type=float, default=1.0, help="match the pair resized by this factor (default 1)")
    p.add_argument("--out", type=Path, required=True, help="DISP.pfm (disparities) or X.ply (a range scan)")
    p.add_argument("--no-check", action="store_true", help="skip the check that the pair is rectified")
    p.add_argument("--repeat", type=int_at_least(1), default=1, help=argparse.SUPPRESS)  # benchmarks
    return p


def _read(path: Path):
    from scanner.io.images import read_image

    return read_image(path)


def _options(method: str, items: list[str]):
    import dataclasses
    import typing

    from scanner.methods.base import parse_options
    from scanner.stereo import options_class

    cls = options_class(method)
    values: dict = name_values(items, option="--option")
    hints = typing.get_type_hints(cls)
    for name, value in list(values.items()):
        if name in hints and typing.get_origin(hints[name]) is tuple:
            try:
                values[name] = tuple(int(v) for v in value.lower().replace(",", "x").split("x"))
            except ValueError:
                raise ScannerError(f"--option {name}={value!r}: give two whole numbers, e.g. {name}=7x9") from None
    del dataclasses
    return parse_options(cls, values, what=f"the {method} matcher")


def run(args: argparse.Namespace) -> int:
    out = args.out
    if out.suffix.lower() not in (".pfm", ".ply"):
        raise ScannerError(f"--out must end in .pfm (a disparity map) or .ply (a range scan), got {out.name}")
    if out.suffix.lower() == ".ply" and args.calibration is None:
        raise ScannerError("--out X.ply needs --calibration RIG.json (the baseline and focal length give metres)")
    if not 0.05 <= args.scale <= 4:
        raise ScannerError(f"--scale must be in 0.05..4, got {args.scale}")
    t0 = time.perf_counter()
    left, right = _read(args.left), _read(args.right)
    if left.shape[:2] != right.shape[:2]:
        raise ScannerError(f"{args.left.name} is {left.shape[1]}x{left.shape[0]} but {args.right.name} is "
                           f"{right.shape[1]}x{right.shape[0]}; a stereo pair has one size")
    from scanner.stereo import match
    from scanner.stereo.disparity import check_range

    options = _options(args.method, args.option)
    rectification = None
    if args.calibration is not None:
        rectification = _rectification(args.calibration, left.shape[1], left.shape[0])
        left, right = rectification.remap(left, right)
    min_disp, max_disp = args.min_disp, args.max_disp
    if args.scale != 1.0:
        import cv2

        size = (max(8, round(left.shape[1] * args.scale)), max(8, round(left.shape[0] * args.scale)))
        left, right = (cv2.resize(im, size, interpolation=cv2.INTER_AREA) for im in (left, right))
        min_disp, max_disp = int(min_disp * args.scale) - 1 * (args.scale < 1), int(-(-max_disp * args.scale // 1))
    check_range(min_disp, max_disp, left.shape[1])
    if not args.no_check:
        from scanner.stereo.rectified import check_rectified
        check_rectified(left, right)
    for _ in range(args.repeat):
        t = time.perf_counter()
        result = match(left, right, method=args.method, min_disp=min_disp, max_disp=max_disp, options=options)
        t_match = time.perf_counter() - t
    if out.suffix.lower() == ".pfm":
        written = _write_disparity(out, result)
    else:
        written = _write_scan(out, result, rectification, args.scale)
    h, w = result.shape
    filled = f", {100 * float(result.filled.mean()):.1f}% filled" if result.filled.any() else ""
    print(f"{args.method}: matched {100 * result.share_matched:.1f}% of {w}x{h} pixels{filled}, disparities "
          f"{min_disp}..{max_disp - 1}, in {t_match:.2f} s (total {time.perf_counter() - t0:.2f} s) -> "
          f"{', '.join(str(p) for p in written)}")
    return 0


def _rectification(path: Path, width: int, height: int):
    from calibration.rig_calibration import RigCalibration
    from calibration.stereo import rectify_pair

    if path.suffix.lower() in (".yaml", ".yml", ".xml"):
        from calibration.opencv_storage import read_opencv
        calibration = read_opencv(path)
    else:
        calibration = RigCalibration.load(path)
    if calibration.stereo is None:
        raise ScannerError(f"{path} has no stereo pair; calibrate one with 'scanner calibrate stereo'")
    if calibration.camera.shape != (height, width):
        raise ScannerError(f"the images are {width}x{height} but {path.name}'s left camera is "
                           f"{calibration.camera.width}x{calibration.camera.height}; use the calibration of this "
                           f"pair at this resolution")
    return rectify_pair(calibration.camera, calibration.stereo)


def _write_disparity(out: Path, result) -> list[Path]:
    from scanner.io.pfm import write_pfm
    from scanner.io.previews import disparity_preview, write_image

    write_pfm(out, result.disparity)
    preview = out.with_suffix(".png")
    write_image(preview, disparity_preview(result.disparity, result.min_disp, result.max_disp))
    return [out, preview]


def _write_scan(out: Path, result, rectification, scale: float) -> list[Path]:
    import numpy as np

    from calibration import frames
    from scanner.geometry.disparity_scan import disparity_to_range_scan
    from scanner.io.ply import write_ply
    from scanner.stereo.disparity import DisparityMap

    if scale != 1.0:
        import cv2
        w, h = rectification.size
        up = lambda a, interp: cv2.resize(a, (w, h), interpolation=interp)
        result = DisparityMap(up(result.disparity, cv2.INTER_NEAREST) / scale, up(result.confidence, cv2.INTER_NEAREST),
                              round(result.min_disp / scale), round(result.max_disp / scale),
                              up(result.filled.astype(np.uint8), cv2.INTER_NEAREST) > 0)
    scan = disparity_to_range_scan(result, rectification)
    if scan.count == 0:
        raise ScannerError("no pixel gave a 3D point (nothing matched at a positive disparity)")
    camera_from_rect = rectification.camera_from_rectified()
    points = frames.apply(camera_from_rect, scan.points[scan.valid].astype(np.float64))
    normals = frames.rotate(camera_from_rect, scan.normals[scan.valid].astype(np.float64))
    write_ply(out, points, np.zeros((0, 3), np.int64), normals,
              comments=[f"range scan from stereo, {scan.count} points"],
              frame_comment="frame: left camera (x right, y down, z forward)")
    return [out]
