"""One structured-light view, from captured frames to a posed, cropped range scan."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.decoding.graycode import (
    GrayCodeDecoding,
    GrayCodeSequence,
    GrayDecodeOptions,
    decode_gray_code,
)
from scanner.decoding.stripe_subpixel import refine_stripes
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.triangulation import TriangulationOptions, triangulate
from scanner.geometry.turntable_pose import turntable_from_camera
from scanner.geometry.working_volume import WorkingVolume


@dataclass(frozen=True)
class ViewOptions:
    """How a structured-light view is turned into a range scan."""

    decode: GrayDecodeOptions = GrayDecodeOptions()
    triangulation: TriangulationOptions = TriangulationOptions()
    subpixel: bool = True


@dataclass(eq=False)
class ViewProducts:
    """The range scan of a view and the intermediate maps (for previews and diagnostics)."""

    scan: RangeScan
    decoding: GrayCodeDecoding
    projector_x: np.ndarray
    projector_y: np.ndarray
    timings_s: dict[str, float]


def process_view(frames: np.ndarray, sequence: GrayCodeSequence, calibration: RigCalibration,
                 angle_deg: float, *, volume: WorkingVolume,
                 options: ViewOptions = ViewOptions()) -> ViewProducts:
    """Decode, triangulate, pose (from the reported angle) and crop one view."""
    if calibration.projector is None:
        raise ScannerError("the rig calibration has no projector; structured light needs one")
    if frames.shape[1:] != calibration.camera.shape:
        raise ScannerError(f"frames are {frames.shape[2]}x{frames.shape[1]} but the calibrated camera is "
                           f"{calibration.camera.width}x{calibration.camera.height}; use the calibration "
                           f"of this camera at this resolution")
    t0 = time.perf_counter()
    dec = decode_gray_code(frames, sequence, options=options.decode)
    t1 = time.perf_counter()
    if options.subpixel:
        px, _ = refine_stripes(dec.column, dec.column_valid, frames, sequence, axis="col", step=dec.column_step)
        py, _ = refine_stripes(dec.row, dec.row_valid, frames, sequence, axis="row", step=dec.row_step)
    else:     # stripe centres
        px = np.where(dec.column_valid, dec.column + 0.5 * (dec.column_step - 1), np.nan).astype(np.float32)
        py = np.where(dec.row_valid, dec.row + 0.5 * (dec.row_step - 1), np.nan).astype(np.float32)
    t2 = time.perf_counter()
    conf = np.where(dec.row_valid, np.minimum(dec.column_margin, dec.row_margin), dec.column_margin)
    scan = triangulate(calibration.camera, calibration.projector, calibration.camera_from_projector,
                       px, py, confidence=conf, options=options.triangulation)
    scan = scan.with_pose(turntable_from_camera(calibration.camera_from_base, angle_deg))
    scan.angle_deg = float(angle_deg)
    scan = volume.crop(scan)
    t3 = time.perf_counter()
    return ViewProducts(scan, dec, px, py, {"decode": t1 - t0, "subpixel": t2 - t1, "triangulate": t3 - t2})
