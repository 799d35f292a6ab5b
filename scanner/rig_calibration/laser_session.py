"""Calibrating the laser planes: board views with the laser on (and off), stripes, plane fits.

Capture (:func:`capture_laser_calibration`): the operator holds the board at
``poses`` hand-held poses; at each, one frame with every laser off and one
with each laser on alone are written to the folder (``pose_NN_off.png``,
``pose_NN_laserK.png``) before anything is estimated. Estimation
(:func:`calibrate_laser_folder`, :func:`calibrate_laser_images`): per view the
board is detected (in the laser-off frame when there is one), its pose
solved, and the stripe searched only inside the board's outline grown by
``margin_squares`` squares (the laser on the background is not on the board's
plane); the stripe pixels go to :func:`calibration.laser_planes.fit_laser_plane`.

Without laser-off frames (the desktop-turntable captures have none) the
stripe finder's top-hat background is used, and the board is detected in the
laser-on image itself.
"""

from __future__ import annotations

import json
import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibration.atomic_io import write_text_atomic
from calibration.boards import Board, parse_board
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.laser_planes import (
    LaserPlaneFit,
    LaserPlaneOptions,
    board_pose,
    board_region,
    fit_laser_plane,
    points_on_board,
)
from calibration.rig_calibration import RigCalibration
from drivers.rig import Rig
from scanner.decoding.laser_stripe import StripeOptions, find_stripe, laser_signal
from scanner.io.images import read_image, to_grey, write_png
from scanner.progress.events import iterate

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LaserCalibrationOptions:
    """Settings of a laser-plane calibration.

    Attributes
    ----------
    board : str
        Board spec.
    poses : int
        Hand-held board poses to capture.
    margin_squares : float
        The stripe is searched on the board's pattern grown by this many squares.
    channel : int or None
        Colour images: the laser's channel (1: green); None averages the channels.
    stripe : StripeOptions
    plane : LaserPlaneOptions
    threads : int
        Images processed at once by :func:`calibrate_laser_images`.
    """

    board: str = "checkerboard:9x7:0.025"
    poses: int = 10
    margin_squares: float = 1.0
    channel: int | None = None
    stripe: StripeOptions = field(default_factory=StripeOptions)
    plane: LaserPlaneOptions = field(default_factory=LaserPlaneOptions)
    threads: int = 2


@dataclass(frozen=True, eq=False)
class LaserView:
    """One board pose: its name, ``camera_from_board`` and the stripe pixels (N, 2) of each laser."""

    name: str
    camera_from_board: np.ndarray
    pixels: list




def extract_view(name: str, board: Board, camera: CameraModel, on_images: list[np.ndarray],
                 off_image: np.ndarray | None, *, options: LaserCalibrationOptions) -> LaserView | None:
    """Board pose and stripe pixels of one pose; None when the board is not found."""
    detection = board.detect(to_grey(off_image if off_image is not None else on_images[0]))
    if detection is None:
        return None
    pose = board_pose(camera, detection)
    if pose is None:
        return None
    w_m, h_m = board.pattern_size_m
    m = options.margin_squares * board.square_m
    region = board_region(camera, pose, (-m, w_m + m), (-m, h_m + m))
    pixels = []
    for on in on_images:
        stripe = find_stripe(laser_signal(on, off_image, channel=options.channel), allowed=region,
                             options=options.stripe)
        pixels.append(stripe.pixels()[0])
    return LaserView(name, pose, pixels)


def fit_views(camera: CameraModel, views: list[LaserView], laser: int, *,
              options: LaserCalibrationOptions) -> LaserPlaneFit:
    """The plane of laser ``laser`` from the views' stripe pixels."""
    pts, ids = [], []
    for k, v in enumerate(views):
        p = points_on_board(camera, v.camera_from_board, v.pixels[laser])
        pts.append(p)
        ids.append(np.full(len(p), k))
    if not pts:
        raise ScannerError("no view shows the board; check the board spec and the images")
    return fit_laser_plane(np.concatenate(pts), view_ids=np.concatenate(ids), view_names=[v.name for v in views],
                           options=options.plane)


def _read(path: Path) -> np.ndarray:
    return read_image(path)


def calibrate_laser_images(paths: list[Path], camera: CameraModel, *, off_paths: list[Path] | None = None,
                           options: LaserCalibrationOptions = LaserCalibrationOptions()) -> LaserPlaneFit:
    """One laser's plane from images of the board crossed by its line (and optional laser-off images)."""
    if off_paths is not None and len(off_paths) != len(paths):
        raise ScannerError(f"{len(paths)} laser images but {len(off_paths)} laser-off images; give one "
                           f"laser-off image per laser image, in the same order, or none")
    board = parse_board(options.board)

    def one(k: int) -> LaserView | None:
        path = paths[k]
        on = _read(Path(path))
        if on.shape[:2] != camera.shape:
            raise ScannerError(f"{path} is {on.shape[1]}x{on.shape[0]} but the camera calibration is for "
                               f"{camera.width}x{camera.height}")
        off = _read(Path(off_paths[k])) if off_paths is not None else None
        return extract_view(Path(path).name, board, camera, [on], off, options=options)

    # Threads: board detection is OpenCV's and releases the GIL (a failed search takes ~1 s).
    with ThreadPoolExecutor(max_workers=max(1, options.threads)) as pool:
        found = list(iterate(pool.map(one, range(len(paths))), "laser_calibration_estimate",
                             "laser calibration: stripes on the board", total=len(paths), unit="image"))
    views = [v for v in found if v is not None]
    missing = [Path(p).name for p, v in zip(paths, found) if v is None]
    if missing:
        log.warning("board not found in %d of %d images (%s)", len(missing), len(paths), ", ".join(missing[:5]))
    if len(views) < options.plane.min_views:
        raise ScannerError(f"board {options.board} found in only {len(views)} of {len(paths)} images; "
                           f"check the board spec (inner corners) and the images")
    return fit_views(camera, views, 0, options=options)


def capture_laser_calibration(folder: Path, rig: Rig, *, operator=None,
                              options: LaserCalibrationOptions = LaserCalibrationOptions()) -> list[Path]:
    """Capture the board poses with each laser on and all off; returns the pose manifest path(s)."""
    folder = Path(folder)
    operator = operator or getattr(rig, "operator", None)
    if rig.laser is None:
        raise ScannerError("this rig has no lasers to calibrate; add a [laser] section to the rig file")
    if operator is None:
        raise ScannerError("nobody to place the calibration board: this rig has no operator")
    folder.mkdir(parents=True, exist_ok=True)
    operator.use_board(options.board)
    n = rig.laser.count
    records = []
    for i in iterate(range(options.poses), "laser_calibration_capture", "laser calibration: board views",
                     unit="pose"):
        operator.place_board(i)
        names = {"off": f"pose_{i:02d}_off.png"}
        for k in range(n):
            rig.laser.set_laser(k, False)
        write_png(folder / names["off"], to_grey(rig.camera.capture().image))
        for k in range(n):
            rig.laser.set_laser(k, True)
            names[f"laser{k}"] = f"pose_{i:02d}_laser{k}.png"
            write_png(folder / names[f"laser{k}"], to_grey(rig.camera.capture().image))
            rig.laser.set_laser(k, False)
        records.append(names)
    if hasattr(operator, "remove_board"):
        operator.remove_board()
    manifest = folder / "laser_calibration.json"
    write_text_atomic(manifest, json.dumps({"board": options.board, "lasers": n, "poses": records}, indent=1))
    return [manifest]


def calibrate_laser_folder(folder: Path, camera: CameraModel, *,
                           options: LaserCalibrationOptions = LaserCalibrationOptions()) -> list[LaserPlaneFit]:
    """Every laser's plane from a folder written by :func:`capture_laser_calibration`."""
    folder = Path(folder)
    manifest = json.loads((folder / "laser_calibration.json").read_text())
    board = parse_board(manifest["board"])
    n = int(manifest["lasers"])
    views = []
    for rec in iterate(manifest["poses"], "laser_calibration_estimate", "laser calibration: stripes on the board",
                       unit="pose"):
        off = _read(folder / rec["off"])
        on = [_read(folder / rec[f"laser{k}"]) for k in range(n)]
        for image, name in zip([off, *on], [rec["off"], *(rec[f"laser{k}"] for k in range(n))]):
            if image.shape[:2] != camera.shape:
                raise ScannerError(f"{folder / name} is {image.shape[1]}x{image.shape[0]} but the camera "
                                   f"calibration is for {camera.width}x{camera.height}; use the calibration "
                                   f"of this camera at this resolution")
        view = extract_view(rec["off"], board, camera, on, off, options=options)
        if view is not None:
            views.append(view)
    return [fit_views(camera, views, k, options=options) for k in range(n)]


def with_laser_planes(calibration: RigCalibration, fits: list[LaserPlaneFit]) -> RigCalibration:
    """``calibration`` with its laser planes (and ``quality["laser"]``) replaced by the fits."""
    calibration.laser_planes = [f.plane for f in fits]
    calibration.quality = {**calibration.quality, "laser": [f.quality() for f in fits]}
    return calibration
