"""Ray-plane triangulation of laser-stripe pixels.

A stripe pixel's undistorted camera ray ``X = lam * r`` (``r = (x/z, y/z, 1)``,
through the full lens model with :meth:`CameraModel.undistort_pixels`) meets the
laser plane ``n . X = d`` at ``lam = d / (n . r)``; ``lam`` is then the point's
camera-frame depth. Rays nearly parallel to the plane (angle below
``min_angle_deg``) are dropped: their depth error grows as 1 / sin(angle).
"""

from __future__ import annotations

import numpy as np

from calibration.camera_model import CameraModel
from calibration.rig_calibration import LaserPlane


def intersect_rays(rays: np.ndarray, plane: LaserPlane, *, min_angle_deg: float = 2.0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Points where rays ``(x/z, y/z, 1)`` (..., 3) meet ``plane``.

    Returns
    -------
    points : (..., 3) float64
        Camera-frame points; NaN where the ray misses (behind the camera or too grazing).
    sin_angle : (...) float64
        Sine of the angle between each ray and the plane (0 where missed).
    """
    r = np.asarray(rays, dtype=np.float64)
    n = np.asarray(plane.normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    nr = r @ n
    norm_r = np.linalg.norm(r, axis=-1)
    sin_angle = np.abs(nr) / norm_r
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = plane.distance_m / np.linalg.norm(plane.normal) / nr
    ok = np.isfinite(lam) & (lam > 0) & (sin_angle >= np.sin(np.deg2rad(min_angle_deg)))
    points = np.where(ok[..., None], lam[..., None] * r, np.nan)
    return points, np.where(ok, sin_angle, 0.0)


def triangulate_pixels(camera: CameraModel, pixels: np.ndarray, plane: LaserPlane, *,
                       min_angle_deg: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points of stripe pixels ``(x, y)`` (N, 2) on a laser plane.

    Returns the points (N, 3) (NaN where missed) and the sines of the ray-plane angles (N,).
    """
    pix = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    if len(pix) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    xy = camera.undistort_pixels(pix)
    rays = np.column_stack([xy, np.ones(len(xy))])
    return intersect_rays(rays, plane, min_angle_deg=min_angle_deg)


def plane_depth_map(camera: CameraModel, plane: LaserPlane) -> np.ndarray:
    """(H, W, 3) float64: every pixel centre's point on the plane (NaN where it misses)."""
    points, _ = intersect_rays(camera.pixel_rays(), plane, min_angle_deg=0.5)
    return points
