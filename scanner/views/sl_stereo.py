"""One structured-light-assisted stereo view: Gray codes decoded in both cameras, matched along
rectified rows, triangulated by the stereo pair alone.

Each camera's frames are decoded on their own (:func:`scanner.decoding.graycode.decode_gray_code`,
sub-pixel stripe edges), giving continuous projector coordinates per raw pixel; the coordinate
maps are resampled into the rectified pair (bilinear; a sample touching an undecoded pixel is
undecoded) and matched row by row (:func:`scanner.stereo.codes.match_codes`). Only the
projector's pattern size is used (to decode), never its calibration: depth comes from the two
cameras, as in the Middlebury 2003 ground truth.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.decoding.graycode import GrayCodeSequence, GrayDecodeOptions, decode_gray_code
from scanner.decoding.stripe_subpixel import refine_stripes
from scanner.geometry.working_volume import WorkingVolume
from scanner.stereo.codes import CodeMatchOptions, match_codes
from scanner.views.active_stereo import StereoViewProducts
from scanner.views.stereo_pair import StereoGeometry, stereo_geometry


@dataclass(frozen=True)
class SLStereoOptions:
    """How a structured-light stereo view is decoded and matched."""

    decode: GrayDecodeOptions = field(default_factory=GrayDecodeOptions)
    subpixel: bool = True
    match: CodeMatchOptions = field(default_factory=CodeMatchOptions)
    scale: float = 1.0


def projector_coordinates(frames: np.ndarray, sequence: GrayCodeSequence, *, decode: GrayDecodeOptions | None = None,
                          subpixel: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Continuous projector column and row per pixel (NaN where undecoded) of one camera's frames."""
    dec = decode_gray_code(frames, sequence, options=decode or GrayDecodeOptions())
    if subpixel:
        u, _ = refine_stripes(dec.column, dec.column_valid, frames, sequence, axis="col", step=dec.column_step)
        v = (refine_stripes(dec.row, dec.row_valid, frames, sequence, axis="row", step=dec.row_step)[0]
             if dec.row_valid.any() else None)
    else:     # stripe centres
        u = np.where(dec.column_valid, dec.column + 0.5 * dec.column_step, np.nan).astype(np.float32)
        v = (np.where(dec.row_valid, dec.row + 0.5 * dec.row_step, np.nan).astype(np.float32)
             if dec.row_valid.any() else None)
    return u.astype(np.float32), None if v is None else v.astype(np.float32)


def rectify_codes(geometry: StereoGeometry, u: np.ndarray, v: np.ndarray | None, *, side: str):
    """A camera's code maps resampled into the rectified pair at the matching scale."""
    rect = geometry.rectification
    maps = rect.left_maps if side == "left" else rect.right_maps
    if geometry.scale != 1.0:
        w, h = geometry.matched.size
        maps = tuple(cv2.resize(m, (w, h), interpolation=cv2.INTER_LINEAR) for m in maps)
    out = []
    for c in (u, v):
        if c is None:
            out.append(None)
            continue
        out.append(cv2.remap(c, *maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan))
    return out


def process_sl_stereo_view(left_frames: np.ndarray, right_frames: np.ndarray, sequence: GrayCodeSequence,
                           calibration: RigCalibration, angle_deg: float, *, volume: WorkingVolume,
                           options: SLStereoOptions | None = None) -> StereoViewProducts:
    """Decode both cameras, match the codes along rectified rows and triangulate one view."""
    options = options or SLStereoOptions()
    if left_frames.shape[1:3] != calibration.camera.shape:
        raise ScannerError(f"frames are {left_frames.shape[2]}x{left_frames.shape[1]} but the calibrated camera is "
                           f"{calibration.camera.width}x{calibration.camera.height}")
    t0 = time.perf_counter()
    ul, vl = projector_coordinates(left_frames, sequence, decode=options.decode, subpixel=options.subpixel)
    ur, vr = projector_coordinates(right_frames, sequence, decode=options.decode, subpixel=options.subpixel)
    t1 = time.perf_counter()
    geometry = stereo_geometry(calibration, scale=options.scale)
    (ul, vl), (ur, vr) = (rectify_codes(geometry, ul, vl, side="left"), rectify_codes(geometry, ur, vr, side="right"))
    lo, hi = geometry.disparity_range(volume, calibration.camera_from_base)
    disparity = match_codes(ul, ur, v_left=vl, v_right=vr, min_disp=lo, max_disp=hi, options=options.match)
    t2 = time.perf_counter()
    scan = geometry.range_scan(disparity, calibration, angle_deg, volume=volume)
    t3 = time.perf_counter()
    return StereoViewProducts(scan, disparity, {"decode": t1 - t0, "match": t2 - t1, "triangulate": t3 - t2})
