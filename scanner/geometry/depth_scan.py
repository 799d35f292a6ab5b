"""Depth images as range scans: a depth camera (an OAK's on-device stereo) as one more range source.

A depth image (metres along the camera's z axis, NaN where unknown) and the
camera model it is aligned to give an organised :class:`RangeScan`, which the
registration and fusion stages take like any other. The confidence falls off
with the square of the depth, as a stereo camera's depth error grows (disparity
error fixed, depth error ~ z^2 / (f B)), and with grazing incidence.
"""

from __future__ import annotations

import numpy as np

from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from scanner.geometry.grid_normals import grid_normals
from scanner.geometry.range_scan import RangeScan


def depth_to_range_scan(depth_m: np.ndarray, camera: CameraModel, *, min_depth_m: float = 0.05,
                        max_depth_m: float = 5.0, reference_depth_m: float = 0.5,
                        turntable_from_camera: np.ndarray | None = None, angle_deg: float = 0.0) -> RangeScan:
    """An organised range scan from a depth image aligned to ``camera``.

    Parameters
    ----------
    depth_m : (H, W) float array
        Depth along the camera's z axis in metres; NaN, 0 or out of [min_depth_m, max_depth_m] is unknown.
    camera : CameraModel
        The camera the depth is aligned to (its rays include the lens distortion).
    reference_depth_m : float
        Depth at which the depth term of the confidence is 1 (it falls as (reference / z)^2 beyond).
    turntable_from_camera : (4, 4) array, optional
        The view's pose (identity when omitted).
    angle_deg : float
        Turntable angle of the view, if any.
    """
    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.shape != camera.shape:
        raise ScannerError(f"the depth image is {depth.shape[1]}x{depth.shape[0]} but the camera model is "
                           f"{camera.width}x{camera.height}; use the model the depth is aligned to")
    with np.errstate(invalid="ignore"):
        known = np.isfinite(depth) & (depth >= min_depth_m) & (depth <= max_depth_m)
    points = np.where(known[..., None], camera.pixel_rays() * depth[..., None], np.nan).astype(np.float32)
    normals, defined, incidence = grid_normals(points, known)
    valid = known & defined
    with np.errstate(divide="ignore", invalid="ignore"):
        depth_term = np.minimum(1.0, (reference_depth_m / depth) ** 2)
    confidence = np.where(valid, np.clip(depth_term * incidence, 0.0, 1.0), 0.0).astype(np.float32)
    points[~valid] = np.nan
    normals[~valid] = 0
    return RangeScan(points, valid, confidence, normals.astype(np.float32), camera,
                     np.eye(4) if turntable_from_camera is None else np.asarray(turntable_from_camera, float),
                     float(angle_deg))
