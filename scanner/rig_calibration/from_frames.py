"""Calibrating camera, projector, projector response and turntable from the frames of a session folder.

Layout of a calibration folder (written by :mod:`scanner.rig_calibration.session`; the
``scanner calibrate projector|turntable`` commands read the same layout from real captures)::

    poses/frames/view_NNN/         one hand-held board pose: the Gray-code sequence
                                   (columns and rows, with inverses) as written by
                                   scanner.rig_calibration.view_capture, 000_white.png first, view.json last
    response/level_LLL.png         the board under uniform grey level LLL (0..255)
    response/exposure_EEEEEE.png   under full white at exposure EEEEEE microseconds
    response/response.json         levels, exposures and files (written last)
    turntable/frames/view_NNN/     the board standing on the platform: 000_white.png,
                                   view.json with the turntable's reported angle_deg
    platform/frames/view_000/      the board lying flat (print up) on the platform
    session.json                   board spec, projector size, options
    rig_calibration.json           the result (written last)

Decoding uses :mod:`scanner.decoding.graycode` and :mod:`scanner.decoding.stripe_subpixel`; the estimators are
those of :mod:`calibration`.
"""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from calibration.boards import Board
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.intrinsics import IntrinsicsOptions, IntrinsicsResult, calibrate_camera
from calibration.projector_calibration import (
    ProjectorCalibrationOptions,
    ProjectorCalibrationResult,
    ProjectorView,
    calibrate_projector,
)
from calibration.projector_response import (
    ProjectorResponse,
    fit_camera_gamma,
    fit_projector_response,
)
from calibration.turntable_axis import (
    TurntableAxisResult,
    TurntableView,
    board_pose,
    fit_turntable_axis,
)
from scanner.decoding.graycode import decode_gray_code, gray_code_sequence
from scanner.decoding.stripe_subpixel import refine_stripes
from scanner.rig_calibration.view_capture import ViewRecord, load_view_frames

log = logging.getLogger(__name__)


def read_image(path: Path) -> np.ndarray:
    """A frame as stored (grey uint8/uint16), or a :class:`ScannerError` naming the file."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ScannerError(f"cannot read frame {path}; capture it again")
    return img


def view_records(folder: Path) -> list[ViewRecord]:
    """The complete views (with ``view.json``) under ``folder/frames``, in index order."""
    out = []
    for p in sorted((Path(folder) / "frames").glob("view_*/view.json")):
        try:
            out.append(ViewRecord.load(p))
        except (ValueError, KeyError, TypeError) as e:
            raise ScannerError(f"{p} is not a view record ({e}); capture that view again") from None
    return out


def _require(records: list, folder: Path, what: str) -> None:
    if not records:
        raise ScannerError(f"no captured views in {folder / 'frames'} (expected view_NNN/view.json); "
                           f"{what}")


def calibrate_camera_from_poses(folder: Path, board: Board, *,
                                options: IntrinsicsOptions | None = None) -> IntrinsicsResult:
    """Camera intrinsics from the white frames of the hand-held poses in ``folder``."""
    records = view_records(folder)
    _require(records, folder, "capture the hand-held board poses first")
    options = options or IntrinsicsOptions()
    images = []
    for rec in records:
        white = next((f for f in rec.frames if f.pattern == "white"), None)
        if white is None:
            raise ScannerError(f"view {rec.index} in {folder} has no white frame; capture it again")
        path = Path(folder) / "frames" / f"view_{rec.index:03d}" / white.file
        images.append((f"view_{rec.index:03d}", read_image(path)))
    return calibrate_camera(images, board, options=options)


def decode_projector_maps(frames: np.ndarray, projector_size: tuple[int, int], *,
                          region: tuple[slice, slice] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel projector column and row maps (float32, NaN invalid) of one Gray-code capture.

    ``region`` (rows, cols) limits the decoding to a part of the image (the rest is NaN): the
    board's neighbourhood is all the projector calibration needs, and a third of the pixels.
    """
    sequence = gray_code_sequence(*projector_size)
    h, w = frames.shape[1:]
    rows, cols = region or (slice(0, h), slice(0, w))
    crop = np.ascontiguousarray(frames[:, rows, cols])
    dec = decode_gray_code(crop, sequence)
    px = np.full((h, w), np.nan, np.float32)
    py = np.full((h, w), np.nan, np.float32)
    px[rows, cols] = refine_stripes(dec.column, dec.column_valid, crop, sequence, axis="col", step=dec.column_step)[0]
    py[rows, cols] = refine_stripes(dec.row, dec.row_valid, crop, sequence, axis="row", step=dec.row_step)[0]
    return px, py


def _board_region(points: np.ndarray, shape: tuple[int, int]) -> tuple[slice, slice]:
    """The corners' bounding box grown by a tenth of the image (room for the homography windows)."""
    h, w = shape
    m = max(h, w) // 10
    x0, y0 = np.floor(points.min(axis=0)).astype(int) - m
    x1, y1 = np.ceil(points.max(axis=0)).astype(int) + m + 1
    return slice(max(0, y0), min(h, y1)), slice(max(0, x0), min(w, x1))


def calibrate_projector_from_poses(folder: Path, board: Board, camera: IntrinsicsResult,
                                   projector_size: tuple[int, int], *,
                                   options: ProjectorCalibrationOptions | None = None
                                   ) -> ProjectorCalibrationResult:
    """Projector intrinsics and pose from the Gray-code poses in ``folder``.

    ``camera`` is the camera calibration of the same poses (its detections are reused).
    """
    records = view_records(folder)
    _require(records, folder, "capture the hand-held board poses first")
    views = []
    for rec in records:
        name = f"view_{rec.index:03d}"
        det = camera.detections.get(name)
        if det is None:
            log.info("pose %s: board not usable in the camera (%s)", name, camera.rejected.get(name))
            continue
        frames = load_view_frames(Path(folder), rec)
        px, py = decode_projector_maps(frames, projector_size,
                                       region=_board_region(det.image_points, frames.shape[1:]))
        views.append(ProjectorView(name, det, px, py))
    return calibrate_projector(views, camera.camera, projector_size,
                               options=options or ProjectorCalibrationOptions())


def fit_response_from_folder(folder: Path) -> tuple[ProjectorResponse, float]:
    """``(projector response, camera gamma)`` from the frames in ``folder`` (``response.json``)."""
    meta_path = Path(folder) / "response.json"
    if not meta_path.exists():
        raise ScannerError(f"{meta_path} is missing; capture the grey-level ramp (and exposure bracket) first")
    meta = json.loads(meta_path.read_text())
    levels = [int(v) for v in meta["levels"]]
    ramp = [read_image(Path(folder) / f) for f in meta["level_files"]]
    exposures = [float(v) for v in meta.get("exposures_s", [])]
    if exposures:
        bracket = [read_image(Path(folder) / f) for f in meta["exposure_files"]]
        camera_gamma = fit_camera_gamma(exposures, bracket)
    else:
        camera_gamma = float(meta.get("camera_gamma", 1.0))
    return fit_projector_response(levels, ramp, camera_gamma=camera_gamma), camera_gamma


def fit_turntable_from_folders(turntable: Path, platform: Path | None, board: Board, camera: CameraModel, *,
                               board_thickness_m: float = 0.0,
                               board_points: np.ndarray | None = None) -> TurntableAxisResult:
    """The turntable axis from the board standing on the platform at several angles (``turntable``)
    and the platform plane from the board lying flat (``platform``, optional).

    ``board_points`` (by corner id) is the board's shape as the camera calibration estimated it
    (:attr:`calibration.intrinsics.IntrinsicsResult.board_points`); None: the board as designed.
    """
    records = view_records(turntable)
    _require(records, turntable, "capture the board on the platform at several angles")
    views, missing = [], []

    def detect(folder: Path, rec: ViewRecord):
        white = next((f for f in rec.frames if f.pattern == "white"), rec.frames[0])
        image = read_image(Path(folder) / "frames" / f"view_{rec.index:03d}" / white.file)
        if image.shape[:2] != camera.shape:
            raise ScannerError(f"{folder}: frames are {image.shape[1]}x{image.shape[0]} but the camera calibration "
                               f"is {camera.width}x{camera.height}; use the calibration of this camera mode")
        det = board.detect(image)
        if det is not None and board_points is not None:
            det = replace(det, object_points=board_points[det.ids])
        return det

    for rec in records:
        det = detect(turntable, rec)
        if det is None or len(det) < 6:
            missing.append(f"view_{rec.index:03d}")
            continue
        views.append(TurntableView(f"view_{rec.index:03d}", rec.angle_deg, board_pose(det, camera),
                                   det.object_points))
    if missing:
        log.warning("board not found at %d turntable angle(s): %s", len(missing), ", ".join(missing))
    if len(views) < 3:
        raise ScannerError(f"the board was found at only {len(views)} of {len(records)} turntable angles "
                           f"(not in {', '.join(missing)}); keep the board facing the camera and capture "
                           f"angles within about +-60 deg")
    flat = None
    if platform is not None:
        recs = view_records(platform)
        if recs:
            det = detect(platform, recs[0])
            if det is None:
                log.warning("the flat board on the platform was not found; the platform height comes "
                            "from the standing board")
            else:
                flat = board_pose(det, camera)
    return fit_turntable_axis(views, platform_camera_from_board=flat, board_thickness_m=board_thickness_m,
                              camera_x_axis=np.array([1.0, 0.0, 0.0]))
