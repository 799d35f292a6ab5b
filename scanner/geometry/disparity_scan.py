"""Disparity maps of rectified pairs as range scans: depth = f B / d, through the rectification.

The scan keeps the rectified left camera's pixel grid (pinhole, no distortion: the
rectification removed it), with points in that camera's frame; its pose says where that
frame is, so registration and fusion take it like any other range scan. Interpolated
(``filled``) disparities and those below ``min_confidence`` are left out. The confidence
falls with the depth error, which grows as z^2 / (f B) for a fixed disparity error: it is
the matcher's confidence times ``(reference_depth_m / z)^2`` (at most 1), times the cosine
of incidence.
"""

from __future__ import annotations

import numpy as np

from calibration.errors import ScannerError
from calibration.stereo import Rectification
from scanner.geometry.grid_normals import grid_normals
from scanner.geometry.range_scan import RangeScan
from scanner.stereo.disparity import DisparityMap


def disparity_to_range_scan(disparity: DisparityMap, rectification: Rectification, *, min_confidence: float = 0.0,
                            min_depth_m: float = 0.05, max_depth_m: float = 10.0, reference_depth_m: float = 0.5,
                            turntable_from_camera: np.ndarray | None = None, angle_deg: float = 0.0,
                            include_filled: bool = False) -> RangeScan:
    """An organised range scan from the left disparity map of a rectified pair.

    Parameters
    ----------
    disparity : DisparityMap
        In pixels of the rectified pair, of the rectification's size.
    rectification : Rectification
        Of the pair (``P1``, ``P2``: rectified projections; ``R1``: the left camera's rotation).
    min_confidence : float
        Disparities with a lower matcher confidence are left out.
    turntable_from_camera : (4, 4) array, optional
        Pose of the *unrectified* left camera; the scan's pose is this times the rectification's.
    include_filled : bool
        Keep interpolated disparities (off: a range scan holds measurements only).
    """
    camera = rectification.rectified_camera()
    if disparity.shape != camera.shape:
        raise ScannerError(f"the disparity map is {disparity.shape[1]}x{disparity.shape[0]} but the rectified pair "
                           f"is {camera.width}x{camera.height}; match the pair rectified with this calibration")
    f, baseline = rectification.focal_px, rectification.baseline_m
    # Principal points may differ (no CALIB_ZERO_DISPARITY): d_true = d + (cx2 - cx1) in P2's terms.
    offset = float(rectification.P2[0, 2] - rectification.P1[0, 2])
    d = disparity.disparity.astype(np.float64) - offset
    keep = np.isfinite(d) & (d > 0) & (disparity.confidence >= min_confidence)
    if not include_filled:
        keep &= ~disparity.filled
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(keep, f * baseline / d, np.nan)
    keep &= (z >= min_depth_m) & (z <= max_depth_m)
    z = np.where(keep, z, np.nan).astype(np.float32)
    points = (camera.pixel_rays() * z[..., None]).astype(np.float32)
    normals, defined, incidence = grid_normals(points, keep)
    valid = keep & defined
    with np.errstate(divide="ignore", invalid="ignore"):
        depth_term = np.minimum(1.0, (reference_depth_m / z) ** 2)
    base = np.where(disparity.filled, 0.1, np.clip(disparity.confidence, 0.05, 1.0))
    confidence = np.where(valid, np.clip(base * depth_term * incidence, 0.0, 1.0), 0.0).astype(np.float32)
    points[~valid] = np.nan
    normals[~valid] = 0
    pose = np.eye(4) if turntable_from_camera is None else np.asarray(turntable_from_camera, dtype=float)
    return RangeScan(points, valid, confidence, normals.astype(np.float32), camera,
                     pose @ rectification.camera_from_rectified(), float(angle_deg))
