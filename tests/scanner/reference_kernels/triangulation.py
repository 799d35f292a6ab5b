"""Today's (before issue 16) triangulation, in numpy (with the numpy grid normals)."""

from __future__ import annotations

import cv2
import numpy as np

from calibration import frames
from calibration.camera_model import CameraModel
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.triangulation import TriangulationOptions
from tests.scanner.reference_kernels.grid_normals import grid_normals


def _column_plane_depth(a: np.ndarray, rays: np.ndarray, projector_from_camera: np.ndarray) -> np.ndarray:
    """Depth along camera ``rays`` of their intersection with the projector planes ``x/z = a``.

    The plane has normal ``n = (1, 0, -a)`` in the projector frame; in the camera
    frame ``R^T n = R[0] - a R[2]`` and the plane's offset is ``n . t``.
    """
    r = projector_from_camera[:3, :3]
    t = projector_from_camera[:3, 3]
    denom = rays @ r[0] - a * (rays @ r[2])
    with np.errstate(divide="ignore", invalid="ignore"):
        return -(t[0] - a * t[2]) / denom


def _sample(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a float32 image at (x, y), as a flat array (OpenCV's remap, in rows)."""
    n = len(x)
    if n == 0:
        return np.zeros(0, np.float32)
    width = 4096                        # cv2.remap wants maps narrower than 32767
    rows = -(-n // width)
    mx = np.zeros(rows * width, np.float32)
    my = np.zeros(rows * width, np.float32)
    mx[:n], my[:n] = x, y
    out = cv2.remap(image, mx.reshape(rows, width), my.reshape(rows, width), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.ravel()[:n]


def triangulate(camera: CameraModel, projector: CameraModel, camera_from_projector: np.ndarray,
                proj_x: np.ndarray, proj_y: np.ndarray, *, confidence: np.ndarray | None = None,
                options: TriangulationOptions | None = None) -> RangeScan:
    """Triangulate decoded projector coordinates into a range scan.

    Parameters
    ----------
    camera, projector : CameraModel
    camera_from_projector : (4, 4) array
    proj_x, proj_y : (H, W) float arrays
        Projector column and row seen by each camera pixel (pixel-centre
        convention), NaN where unknown. ``proj_y`` may be all NaN (columns only).
    confidence : (H, W) array, optional
        Decoding confidence in [0, 1]; multiplied by the geometric confidence.
    options : TriangulationOptions

    Returns
    -------
    RangeScan
        In the camera frame, with the identity pose.
    """
    h, w = camera.shape
    options = options or TriangulationOptions()
    if proj_x.shape != (h, w) or proj_y.shape != (h, w):
        raise ValueError(f"projector coordinate maps must have the camera's shape {(h, w)}")
    projector_from_camera = frames.invert(camera_from_projector)
    sel = np.isfinite(proj_x)
    ys, xs = np.nonzero(sel)
    # float32 throughout: depth to ~0.1 um and projector pixels to ~1e-4 px, at half the cost.
    rays = camera.pixel_rays()[ys, xs]
    u = proj_x[ys, xs].astype(np.float32)
    v = proj_y[ys, xs].astype(np.float32)
    has_v = np.isfinite(v)
    v_guess = np.where(has_v, v, np.float32(projector.K[1, 2]))

    # Initial depth: the column plane x/z = a of the undistorted projector pixel, with ``a``
    # interpolated from the projector's cached ray grid (Gauss-Newton removes what is left).
    a = _sample(np.ascontiguousarray(projector.pixel_rays()[..., 0]), u, v_guess)
    lam = _column_plane_depth(a, rays, projector_from_camera).astype(np.float32)

    wu = 1.0 / options.sigma_col_px**2
    wv = np.where(has_v, np.float32(1.0 / options.sigma_row_px**2), np.float32(0.0))
    t_pc = projector_from_camera[:3, 3].astype(np.float32)
    ray_p = frames.rotate(projector_from_camera, rays)

    def residual(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        uv, _ = projector.project(depth[:, None] * ray_p + t_pc)
        return uv[:, 0] - u, np.where(has_v, uv[:, 1] - v_guess, 0.0)

    # Gauss-Newton with the derivative taken once at the start (the chord method): the
    # reprojection is nearly linear in depth over the small corrections involved.
    eu, ev = residual(lam)
    step = np.float32(1e-3) * np.maximum(np.abs(lam), np.float32(1e-3))   # ~0.5 px change: well resolved
    eu2, ev2 = residual(lam + step)
    ju, jv = (eu2 - eu) / step, (ev2 - ev) / step
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = 1.0 / (wu * ju * ju + wv * jv * jv)
    for i in range(options.iterations):
        if i:
            eu, ev = residual(lam)
        lam = lam - (wu * ju * eu + wv * jv * ev) * gain
    eu, ev = residual(lam)
    err = np.sqrt(eu**2 + np.where(has_v, ev**2, 0.0))

    points_cam = lam[:, None] * rays
    # Angle between camera ray and projector ray at the point.
    proj_centre = camera_from_projector[:3, 3].astype(np.float32)
    to_proj = proj_centre - points_cam
    cosang = -np.einsum("ij,ij->i", points_cam, to_proj) / np.sqrt(
        np.einsum("ij,ij->i", points_cam, points_cam) * np.einsum("ij,ij->i", to_proj, to_proj))
    angle = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
    ok = np.isfinite(lam) & (lam > 0) & (err <= options.max_reprojection_px) & (angle >= options.min_angle_deg)

    valid = np.zeros((h, w), bool)
    valid[ys[ok], xs[ok]] = True
    points = np.full((h, w, 3), np.nan, np.float32)
    points[ys[ok], xs[ok]] = points_cam[ok]
    normals, defined, incidence = grid_normals(points, valid)
    valid &= defined

    # Geometric confidence: triangulation angle (depth error ~ 1/sin) and incidence on the camera ray.
    sin_angle = np.zeros((h, w), np.float32)
    sin_angle[ys[ok], xs[ok]] = np.sin(np.radians(angle[ok]))
    conf = sin_angle / max(np.sin(np.radians(20.0)), 1e-6) * incidence
    if confidence is not None:
        conf = conf * np.clip(confidence, 0, 1)
    conf = np.where(valid, np.clip(conf, 0, 1), 0).astype(np.float32)
    points[~valid] = np.nan
    normals[~valid] = 0
    return RangeScan(points, valid, conf, normals, camera)
