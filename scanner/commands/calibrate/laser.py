"""``scanner calibrate laser IMAGES... --board SPEC --calibration cam.json --out rig.json``: a laser's plane.

The images show the calibration board crossed by one laser's line, at several
poses (e.g. the desktop-turntable ``laser_calib_images``); laser-off images of
the same poses (``--off``, same order) are optional: without them the stripe
is separated from the background by a top-hat filter.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from calibration.errors import ScannerError

NAME = "laser"

_CHANNELS = {"r": 0, "red": 0, "g": 1, "green": 1, "b": 2, "blue": 2}


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("laser", help="a line laser's plane from views of a board crossed by its line",
                       description="Fit a laser's plane (camera frame) from images of a calibration board "
                                   "crossed by the laser line; writes the rig calibration with the plane and "
                                   "prints its RMS residual.")
    p.add_argument("images", nargs="+", help="laser-on image files, folders or glob patterns")
    p.add_argument("--off", nargs="+", default=None, help="laser-off images of the same poses, same order")
    p.add_argument("--board", required=True, help="board spec, e.g. checkerboard:8x6:0.04")
    p.add_argument("--calibration", required=True, type=Path,
                   help="the camera's calibration: a rig calibration JSON or an OpenCV YAML/XML file")
    p.add_argument("--out", required=True, type=Path, help="rig calibration JSON to write")
    p.add_argument("--laser-index", type=int, default=0, help="which laser this is (default 0)")
    p.add_argument("--channel", default=None, choices=sorted(_CHANNELS),
                   help="colour images: the laser's colour channel (default: the channels' mean)")
    p.add_argument("--margin-squares", type=float, default=1.0,
                   help="search the line on the board's pattern grown by this many squares (default 1)")
    return p


def _load_calibration(path: Path, image_size: tuple[int, int]):
    from calibration.rig_calibration import RigCalibration

    if path.suffix.lower() == ".json":
        return RigCalibration.load(path)
    from calibration.opencv_storage import read_opencv

    return read_opencv(path, image_size=image_size)


def run(args: argparse.Namespace) -> int:
    from calibration.laser_planes import LaserPlaneOptions
    from scanner.commands.calibrate.camera import expand_images
    from scanner.io.images import read_image
    from scanner.rig_calibration.laser_session import (
        LaserCalibrationOptions,
        calibrate_laser_images,
    )

    paths = expand_images(args.images)
    off = expand_images(args.off) if args.off else None
    first = read_image(paths[0])
    calibration = _load_calibration(args.calibration, (first.shape[1], first.shape[0]))
    if args.laser_index < 0:
        raise ScannerError(f"--laser-index must be 0 or more, got {args.laser_index}")
    if args.laser_index > len(calibration.laser_planes):
        raise ScannerError(f"--laser-index {args.laser_index}: the calibration has {len(calibration.laser_planes)} "
                           f"laser plane(s); calibrate laser {len(calibration.laser_planes)} first")
    options = LaserCalibrationOptions(board=args.board, margin_squares=args.margin_squares,
                                      channel=None if args.channel is None else _CHANNELS[args.channel],
                                      plane=LaserPlaneOptions())
    fit = calibrate_laser_images(paths, calibration.camera, off_paths=off, options=options)
    fits_planes = list(calibration.laser_planes)
    quality = list(calibration.quality.get("laser", []))
    quality += [None] * (len(fits_planes) + 1 - len(quality))
    if args.laser_index == len(fits_planes):
        fits_planes.append(fit.plane)
    else:
        fits_planes[args.laser_index] = fit.plane
    quality[args.laser_index] = fit.quality()
    calibration.laser_planes = fits_planes
    calibration.quality = {**calibration.quality, "laser": quality[:len(fits_planes)]}
    calibration.save(args.out)
    q = fit.quality()
    n = fit.plane.normal
    print(f"laser {args.laser_index}: normal ({n[0]:.4f}, {n[1]:.4f}, {n[2]:.4f}), distance "
          f"{fit.plane.distance_m * 1000:.1f} mm, RMS residual {fit.residual_mm:.3f} mm, "
          f"{q['inliers']} of {q['points']} points from {q['views']} views")
    print(f"wrote {args.out}")
    return 0
