"""Camera-projector triangulation into range scans.

Each decoded camera pixel sees a point on its (undistorted) camera ray
``X = lam * r``. The projector saw the same point at the decoded projector
pixel ``(u, v)``. We find ``lam`` minimising the weighted reprojection error in
the projector, ``w_u (u(lam) - u)^2 + w_v (v(lam) - v)^2``, with the projector's
full lens model. Starting from the intersection of the ray with the
projector's (undistorted) column plane, a few Gauss-Newton steps make the
solution exact under distortion. The weights are inverse variances: the axis
across the baseline carries the depth information and dominates by itself,
because the other one hardly changes along the ray.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration import frames
from calibration.camera_model import CameraModel
from scanner.range_scan import RangeScan


@dataclass(frozen=True)
class TriangulationOptions:
    """Options of :func:`triangulate`.

    Attributes
    ----------
    sigma_col_px, sigma_row_px : float
        Expected error of the decoded projector column / row (projector pixels).
    iterations : int
        Gauss-Newton steps after the plane intersection.
    max_reprojection_px : float
        Pixels whose remaining projector reprojection error exceeds this are dropped.
    min_angle_deg : float
        Pixels whose camera and projector rays meet at less than this angle are dropped.
    """

    sigma_col_px: float = 0.3
    sigma_row_px: float = 0.3
    iterations: int = 3
    max_reprojection_px: float = 1.5
    min_angle_deg: float = 3.0


def _intersect_plane(normal_p: np.ndarray, rays: np.ndarray, projector_from_camera: np.ndarray) -> np.ndarray:
    """Depth along ``rays`` (camera frame) of the projector-frame planes through its centre with ``normal_p``."""
    r = projector_from_camera[:3, :3]
    t = projector_from_camera[:3, 3]
    n_cam = normal_p @ r          # (N, 3): R^T n for each row
    denom = np.einsum("ij,ij->i", n_cam, rays)
    num = -(normal_p @ t)
    with np.errstate(divide="ignore", invalid="ignore"):
        return num / denom


def triangulate(camera: CameraModel, projector: CameraModel, camera_from_projector: np.ndarray,
                proj_x: np.ndarray, proj_y: np.ndarray, *, confidence: np.ndarray | None = None,
                options: TriangulationOptions = TriangulationOptions()) -> RangeScan:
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
    if proj_x.shape != (h, w) or proj_y.shape != (h, w):
        raise ValueError(f"projector coordinate maps must have the camera's shape {(h, w)}")
    projector_from_camera = frames.invert(camera_from_projector)
    sel = np.isfinite(proj_x)
    ys, xs = np.nonzero(sel)
    rays = camera.pixel_rays()[ys, xs].astype(np.float64)
    u = proj_x[ys, xs].astype(np.float64)
    v = proj_y[ys, xs].astype(np.float64)
    has_v = np.isfinite(v)
    v_guess = np.where(has_v, v, projector.K[1, 2])

    # Initial depth: the column plane x/z = a of the undistorted projector pixel.
    ab = projector.undistort_pixels(np.stack([u, v_guess], axis=-1))
    normal = np.stack([np.ones_like(u), np.zeros_like(u), -ab[:, 0]], axis=-1)
    lam = _intersect_plane(normal, rays, projector_from_camera)

    wu = 1.0 / options.sigma_col_px**2
    wv = np.where(has_v, 1.0 / options.sigma_row_px**2, 0.0)
    r_pc, t_pc = projector_from_camera[:3, :3], projector_from_camera[:3, 3]
    ray_p = rays @ r_pc.T

    def residual(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        uv, _ = projector.project(depth[:, None] * ray_p + t_pc)
        return uv[:, 0] - u, np.where(has_v, uv[:, 1] - v_guess, 0.0)

    for _ in range(options.iterations):
        eu, ev = residual(lam)
        step = 1e-6 * np.maximum(np.abs(lam), 1e-3)
        eu2, ev2 = residual(lam + step)
        ju, jv = (eu2 - eu) / step, (ev2 - ev) / step
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = lam - (wu * ju * eu + wv * jv * ev) / (wu * ju * ju + wv * jv * jv)
    eu, ev = residual(lam)
    err = np.sqrt(eu**2 + np.where(has_v, ev**2, 0.0))

    points_cam = lam[:, None] * rays
    # Angle between camera ray and projector ray at the point.
    proj_centre = camera_from_projector[:3, 3]
    to_cam = -points_cam
    to_proj = proj_centre - points_cam
    cosang = np.einsum("ij,ij->i", to_cam, to_proj) / (np.linalg.norm(to_cam, axis=1) * np.linalg.norm(to_proj, axis=1))
    angle = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
    ok = np.isfinite(lam) & (lam > 0) & (err <= options.max_reprojection_px) & (angle >= options.min_angle_deg)

    valid = np.zeros((h, w), bool)
    valid[ys[ok], xs[ok]] = True
    points = np.full((h, w, 3), np.nan, np.float32)
    points[ys[ok], xs[ok]] = points_cam[ok]
    normals = estimate_normals(points, valid)
    valid &= np.isfinite(normals).all(axis=-1) & (np.abs(normals).sum(axis=-1) > 0)

    # Geometric confidence: triangulation angle (depth error ~ 1/sin) and incidence on the camera ray.
    sin_angle = np.zeros((h, w), np.float32)
    sin_angle[ys[ok], xs[ok]] = np.sin(np.radians(angle[ok]))
    view = -points / np.linalg.norm(np.nan_to_num(points), axis=-1, keepdims=True).clip(1e-9)
    incidence = np.clip(np.einsum("hwc,hwc->hw", np.nan_to_num(normals), np.nan_to_num(view)), 0, 1)
    conf = sin_angle / max(np.sin(np.radians(20.0)), 1e-6) * incidence
    if confidence is not None:
        conf = conf * np.clip(confidence, 0, 1)
    conf = np.where(valid, np.clip(conf, 0, 1), 0).astype(np.float32)
    points[~valid] = np.nan
    normals[~valid] = 0
    return RangeScan(points, valid, conf, normals.astype(np.float32), camera)


def estimate_normals(points: np.ndarray, valid: np.ndarray, *, max_jump_ratio: float = 0.02) -> np.ndarray:
    """Normals of an organised point grid from central differences, oriented towards the sensor.

    Neighbours whose depth differs by more than ``max_jump_ratio`` times the
    depth (a discontinuity) are not used; pixels without usable neighbours in
    both directions get a zero normal.
    """
    p = np.where(valid[..., None], points, np.nan).astype(np.float64)
    z = p[..., 2]

    def diff(axis: int) -> np.ndarray:
        fwd = np.roll(p, -1, axis=axis) - p
        bwd = p - np.roll(p, 1, axis=axis)
        zf = np.abs(np.roll(z, -1, axis=axis) - z)
        zb = np.abs(z - np.roll(z, 1, axis=axis))
        lim = max_jump_ratio * z
        fwd[~(zf <= lim)] = np.nan
        bwd[~(zb <= lim)] = np.nan
        last = [slice(None)] * 3
        last[axis] = -1
        fwd[tuple(last)] = np.nan          # np.roll wraps around: no neighbour past the border
        last[axis] = 0
        bwd[tuple(last)] = np.nan
        # Central where both exist, else one-sided.
        d = np.where(np.isfinite(fwd) & np.isfinite(bwd), 0.5 * (fwd + bwd), np.where(np.isfinite(fwd), fwd, bwd))
        return d

    dx, dy = diff(1), diff(0)
    n = np.cross(dx, dy)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / norm
    flip = np.einsum("hwc,hwc->hw", n, p) > 0
    n[flip] *= -1
    n[~np.isfinite(n).all(axis=-1)] = 0
    return n.astype(np.float32)
