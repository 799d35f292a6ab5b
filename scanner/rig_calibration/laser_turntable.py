"""Calibrating a laser turntable from photographs: camera, laser plane(s) and the axis from platform markers.

What another laser-turntable scanner leaves behind (e.g. the desktop-turntable data set) is
photographs, not a calibration session of this project: hand-held views of a checkerboard,
views of the checkerboard crossed by each laser line, and the platform with ArUco markers at
several turntable angles. Everything is estimated here with this project's estimators:

1. the **camera** from the board views (:func:`calibration.intrinsics.calibrate_camera`);
2. each **laser plane** from the board views crossed by its line
   (:func:`scanner.rig_calibration.laser_session.calibrate_laser_images`);
3. the **turntable axis** from the markers (:func:`calibration.turntable_markers.markers_axis`),
   their layout measured, the sense of rotation found from them;
4. the markers' **scale**: the laser line crosses the platform in the marker views; triangulated
   on the laser plane (whose metric is the checkerboard's) it lies on the platform, so the factor
   that puts the markers' plane through it is the markers' true printed size over the nominal one
   (:func:`calibration.turntable_markers.plane_scale`); the axis is then measured again with the
   corrected size. Without this the axis would sit in the markers' metric and the laser points
   in the board's: a 3% misprint moves the axis by ~1 cm at 40 cm, and the two halves of a
   revolution would not meet. ``marker_scale="nominal"`` trusts the printed size instead.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from calibration import frames
from calibration.boards import parse_board
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.intrinsics import IntrinsicsOptions, calibrate_camera
from calibration.rig_calibration import LaserPlane, RigCalibration
from calibration.turntable_axis import pairs_apart
from calibration.turntable_markers import (
    MarkerAxisResult,
    corner_agreement,
    corners_in_turntable,
    detect_markers,
    markers_axis,
    plane_scale,
)
from scanner.decoding.laser_stripe import find_stripe, laser_signal
from scanner.geometry.laser_triangulation import triangulate_pixels
from scanner.rig_calibration.laser_session import LaserCalibrationOptions, calibrate_laser_images

log = logging.getLogger(__name__)

MARKER_SCALES = ("laser", "nominal")


@dataclass(frozen=True)
class PhotoCalibrationOptions:
    """Settings of :func:`calibrate_laser_turntable`.

    Attributes
    ----------
    board : str
        The checkerboard of the camera and laser views.
    laser_channel : int or None
        The lasers' colour channel (0 red, 1 green, 2 blue); None averages the channels.
    margin_squares : float
        The laser line is searched on the board's pattern grown by this many squares.
    marker_dictionary : str
        The platform markers' ArUco dictionary.
    marker_size_m : float
        Their nominal side.
    marker_scale : {"laser", "nominal"}
        Measure the markers' true size from the laser line on the platform, or trust the nominal one.
    max_scale_change : float
        A measured marker scale further than this from 1 is an error (wrong spec, wrong images).
    threads : int
        Board detection threads.
    """

    board: str = "checkerboard:8x6:0.04"
    laser_channel: int | None = 1
    margin_squares: float = 2.0
    marker_dictionary: str = "DICT_4X4_50"
    marker_size_m: float = 0.03
    marker_scale: str = "laser"
    max_scale_change: float = 0.15
    threads: int = 2

    def __post_init__(self) -> None:
        if self.marker_scale not in MARKER_SCALES:
            raise ValueError(f"marker_scale must be one of {MARKER_SCALES}, got {self.marker_scale!r}")
        if not self.marker_size_m > 0:
            raise ValueError(f"marker_size_m must be positive, got {self.marker_size_m}")


def read_rgb(path: Path) -> np.ndarray:
    """An image file as RGB (or grey as stored); a :class:`ScannerError` naming an unreadable file."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ScannerError(f"cannot read image {path} (not an image or damaged); replace or remove it")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if img.ndim == 3 else img


def _platform_points(image: np.ndarray, detection: dict, camera: CameraModel, plane: LaserPlane,
                     channel: int | None) -> np.ndarray:
    """Camera-frame points of the laser line inside the markers' outline on the platform."""
    hull = cv2.convexHull(np.concatenate(list(detection.values())).astype(np.float32))
    mask = np.zeros(camera.shape, np.uint8)
    cv2.fillConvexPoly(mask, hull.astype(np.int32), 1)
    stripe = find_stripe(laser_signal(image, channel=channel), allowed=mask.astype(bool))
    points, _ = triangulate_pixels(camera, stripe.pixels()[0], plane)
    return points[np.isfinite(points[:, 0])]


def _marker_views(views: Sequence[tuple[str, float, Path]], platform: Path | None, camera: CameraModel,
                  dictionary: str):
    images, detections = {}, []
    for name, angle, path in views:
        img = read_rgb(Path(path))
        if img.shape[:2] != camera.shape:
            raise ScannerError(f"{path} is {img.shape[1]}x{img.shape[0]} but the camera is "
                               f"{camera.width}x{camera.height}")
        images[name] = img
        detections.append((name, float(angle), detect_markers(img, dictionary)))
    flat = None
    if platform is not None:
        images["platform"] = read_rgb(Path(platform))
        flat = detect_markers(images["platform"], dictionary)
    return images, detections, flat


def calibrate_laser_turntable(board_images: Sequence[Path], laser_images: Sequence[Sequence[Path]],
                              platform_views: Sequence[tuple[str, float, Path]], *, platform_image: Path | None = None,
                              options: PhotoCalibrationOptions = PhotoCalibrationOptions()
                              ) -> tuple[RigCalibration, MarkerAxisResult]:
    """A rig calibration (camera, laser planes, turntable axis) from another scanner's photographs.

    Parameters
    ----------
    board_images : paths
        Views of the checkerboard (camera intrinsics).
    laser_images : one sequence of paths per laser
        Views of the checkerboard crossed by that laser's line.
    platform_views : sequence of (name, reported turntable angle in degrees, path)
        The platform with its markers at three or more angles (the laser may be on: it gives the
        markers' scale, ``options.marker_scale="laser"``).
    platform_image : path, optional
        A view of the platform whose plane is taken (default the first of ``platform_views``).

    Returns
    -------
    calibration : RigCalibration
        ``quality`` holds each estimator's figures (``camera``, ``laser``, ``turntable``).
    markers : MarkerAxisResult
        The axis and the markers' layout as measured (``markers.sense`` is -1 when the
        reported angles turn clockwise seen from above).
    """
    t0 = time.perf_counter()
    board = parse_board(options.board)
    grey = []
    for path in board_images:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise ScannerError(f"cannot read image {path} (not an image or damaged); replace or remove it")
        grey.append((Path(path).name, img))
    intrinsics = calibrate_camera(grey, board, options=IntrinsicsOptions(threads=options.threads))
    camera = intrinsics.camera
    t1 = time.perf_counter()
    laser_options = LaserCalibrationOptions(board=options.board, channel=options.laser_channel,
                                            margin_squares=options.margin_squares)
    fits = [calibrate_laser_images(list(paths), camera, options=laser_options) for paths in laser_images]
    t2 = time.perf_counter()
    images, detections, flat = _marker_views(platform_views, platform_image, camera, options.marker_dictionary)
    nominal = options.marker_size_m
    result = markers_axis(detections, camera, size_m=nominal, platform=flat)
    scale_info: dict = {}
    if options.marker_scale == "laser" and fits:
        pts = [_platform_points(images[name], det, camera, fits[0].plane, options.laser_channel)
               for name, _, det in detections if len(det) >= 2]
        pts = np.concatenate(pts) if pts else np.zeros((0, 3))
        s = plane_scale(result.axis.camera_from_base, pts)
        if abs(s - 1.0) > options.max_scale_change:
            raise ScannerError(f"the laser line on the platform puts the markers at {s:.3f} x their nominal size "
                               f"({nominal * 1000:g} mm); check marker_size_mm and the checkerboard spec, or pass "
                               f"--option marker_scale=nominal")
        result = markers_axis(detections, camera, size_m=nominal * s, platform=flat, sense=result.sense)
        heights = frames.apply(frames.invert(result.axis.camera_from_base), pts)[:, 2]
        result.scale_source = "laser line on the platform"
        scale_info = {"scale_factor": round(s, 5), "platform_points": len(pts),
                      "platform_height_mad_mm": round(float(np.median(np.abs(heights)) * 1000), 3)}
        log.info("markers measured %.2f mm by the laser line on the platform (nominal %.2f mm)",
                 nominal * s * 1000, nominal * 1000)
    result.nominal_size_m = nominal
    t3 = time.perf_counter()
    quality = {"camera": {**intrinsics.quality(), "board": board.spec},
               "laser": [f.quality() for f in fits],
               "turntable": {**result.quality(), **scale_info, "marker_dictionary": options.marker_dictionary},
               "timings_s": {"camera": round(t1 - t0, 2), "laser": round(t2 - t1, 2), "turntable": round(t3 - t2, 2)}}
    calibration = RigCalibration(camera=camera, camera_from_base=result.axis.camera_from_base, source="estimated",
                                 laser_planes=[f.plane for f in fits], quality=quality)
    return calibration, result


def check_on_frames(frames_: Sequence[tuple[float, Path]], markers: MarkerAxisResult, calibration: RigCalibration,
                    *, dictionary: str = "DICT_4X4_50", threads: int = 2, min_markers: int = 3) -> dict:
    """The turntable model checked on frames the calibration did not use (e.g. the scan's own).

    Each frame's platform markers (those not hidden by the object; frames showing at least
    ``min_markers``) give their corners in the turntable frame through the calibrated axis and the
    frame's reported angle ``(angle_deg, path)``; corners of frames half a turn apart must
    coincide, and ``adjacent`` (frames one step apart) is the floor that the noise of one marker
    pose sets. Figures from :func:`calibration.turntable_markers.corner_agreement`.
    """
    camera, base = calibration.camera, calibration.camera_from_base

    def corners(item):
        angle, path = item
        return corners_in_turntable(detect_markers(read_rgb(Path(path)), dictionary), markers.layout, camera, base,
                                    angle, min_markers=min_markers)

    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        found = list(pool.map(corners, frames_))
    angles = [a for a, _ in frames_]
    step = 360.0 / len(frames_) if frames_ else 0.0
    return {"frames": len(frames_), "min_markers": min_markers, "frames_with_markers": sum(bool(c) for c in found),
            "half_turn": corner_agreement(found, pairs_apart(angles, 180.0)),
            "adjacent": corner_agreement(found, pairs_apart(angles, step))}
