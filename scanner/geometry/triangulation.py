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

Why numba: the per-pixel solve (plane intersection, three reprojections, the
chord steps, the triangulation angle) and the confidence were some sixty array
passes over a million decoded pixels, about 0.2 s a 1280x1024 view without the
normals. They are one compiled loop here (``cache=True``: compiled once per
machine) that keeps the array version's arithmetic operation for operation:
float32 where it was float32 (the projector model of
:meth:`calibration.camera_model.CameraModel.project` with its coefficients
rounded to float32 as numpy did), float64 for the plane intersection and the
confidence. The bilinear lookup stays OpenCV's ``remap`` and the trigonometry
numpy's, so the range scans are those of the array version
(``tests/scanner/test_kernels_reference.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np

from calibration import frames
from calibration.camera_model import CameraModel
from scanner.geometry.grid_normals import grid_normals
from scanner.geometry.projection import project_point, projection_constants
from scanner.geometry.range_scan import RangeScan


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
    iterations: int = 2
    max_reprojection_px: float = 1.5
    min_angle_deg: float = 3.0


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


# Decoding outliers give correspondences whose rays meet behind a device or nearly in parallel: their
# depths come out infinite or huge, and the arithmetic on them overflows. Those pixels are dropped by
# the validity test, so the warnings say nothing (and would break into a progress bar).
@np.errstate(over="ignore", invalid="ignore", divide="ignore")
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
    # float32 throughout: depth to ~0.1 um and projector pixels to ~1e-4 px, at half the cost.
    u = proj_x[ys, xs].astype(np.float32)
    v = proj_y[ys, xs].astype(np.float32)
    has_v = np.isfinite(v)
    v_guess = np.where(has_v, v, np.float32(projector.K[1, 2]))

    # Initial depth: the column plane x/z = a of the undistorted projector pixel, with ``a``
    # interpolated from the projector's cached ray grid (Gauss-Newton removes what is left).
    a = _sample(np.ascontiguousarray(projector.pixel_rays()[..., 0]), u, v_guess)
    # Gauss-Newton with the derivative taken once at the start (the chord method): the
    # reprojection is nearly linear in depth over the small corrections involved.
    n = len(ys)
    lam, err, cosang = np.empty(n, np.float32), np.empty(n, np.float32), np.empty(n, np.float32)
    points_cam = np.empty((n, 3), np.float32)
    _solve(camera.pixel_rays(), ys, xs, u, v_guess, has_v, a, projector_from_camera,
           projection_constants(projector, np.float32), np.float32(1.0 / options.sigma_col_px**2),
           np.float32(1.0 / options.sigma_row_px**2), int(options.iterations),
           camera_from_projector[:3, 3].astype(np.float32), lam, err, cosang, points_cam)
    # Angle between camera ray and projector ray at the point.
    angle = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
    ok = np.isfinite(lam) & (lam > 0) & (err <= options.max_reprojection_px) & (angle >= options.min_angle_deg)

    valid = np.zeros((h, w), bool)
    valid[ys[ok], xs[ok]] = True
    points = np.full((h, w, 3), np.nan, np.float32)
    points[ys[ok], xs[ok]] = points_cam[ok]
    normals, defined, incidence = grid_normals(points, valid)

    # Geometric confidence: triangulation angle (depth error ~ 1/sin) and incidence on the camera ray.
    sin_angle = np.zeros((h, w), np.float32)
    sin_angle[ys[ok], xs[ok]] = np.sin(np.radians(angle[ok]))
    conf = np.empty((h, w), np.float32)
    decoding = np.zeros((1, 1), np.float32) if confidence is None else np.asarray(confidence)
    _finish(points, normals, valid, defined, sin_angle, incidence, float(max(np.sin(np.radians(20.0)), 1e-6)),
            decoding, confidence is not None, conf)
    return RangeScan(points, valid, conf, normals, camera)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _residual(c, ray_p, t_pc, depth, u, v, has_v):
    px, py = project_point(c, depth * ray_p[0] + t_pc[0], depth * ray_p[1] + t_pc[1], depth * ray_p[2] + t_pc[2])
    return px - u, (py - v if has_v else np.float32(0.0))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _solve(rays, ys, xs, u, v, has_v, a, p_from_c, c, wu, wv_row, iterations, proj_centre,
           lam_out, err_out, cos_out, points_out):
    """Per decoded pixel: depth along its camera ray, remaining reprojection error, cosine of
    the triangulation angle and the point (see :func:`triangulate`)."""
    r = p_from_c[:3, :3]
    t = p_from_c[:3, 3]
    r32 = r.astype(np.float32)
    t_pc = t.astype(np.float32)
    ray_p = np.empty(3, np.float32)
    small = np.float32(1e-3)
    for i in range(len(ys)):
        rx, ry, rz = rays[ys[i], xs[i], 0], rays[ys[i], xs[i], 1], rays[ys[i], xs[i], 2]
        # The column plane x/z = a: normal (1, 0, -a) in the projector frame (float64, as numpy did).
        a64 = np.float64(a[i])
        row0 = np.float64(rx) * r[0, 0] + np.float64(ry) * r[0, 1] + np.float64(rz) * r[0, 2]
        row2 = np.float64(rx) * r[2, 0] + np.float64(ry) * r[2, 1] + np.float64(rz) * r[2, 2]
        lam = np.float32(-(t[0] - a64 * t[2]) / (row0 - a64 * row2))
        for k in range(3):
            ray_p[k] = rx * r32[k, 0] + ry * r32[k, 1] + rz * r32[k, 2]
        wv = wv_row if has_v[i] else np.float32(0.0)
        eu, ev = _residual(c, ray_p, t_pc, lam, u[i], v[i], has_v[i])
        m = abs(lam)
        step = small * (m if (m >= small or np.isnan(m)) else small)
        eu2, ev2 = _residual(c, ray_p, t_pc, lam + step, u[i], v[i], has_v[i])
        ju = (eu2 - eu) / step
        jv = (ev2 - ev) / step
        gain = np.float32(1.0) / (wu * ju * ju + wv * jv * jv)
        for it in range(iterations):
            if it:
                eu, ev = _residual(c, ray_p, t_pc, lam, u[i], v[i], has_v[i])
            lam = lam - (wu * ju * eu + wv * jv * ev) * gain
        eu, ev = _residual(c, ray_p, t_pc, lam, u[i], v[i], has_v[i])
        err_out[i] = np.sqrt(eu * eu + (ev * ev if has_v[i] else np.float32(0.0)))
        lam_out[i] = lam
        x, y, z = lam * rx, lam * ry, lam * rz
        points_out[i, 0], points_out[i, 1], points_out[i, 2] = x, y, z
        tx, ty, tz = proj_centre[0] - x, proj_centre[1] - y, proj_centre[2] - z
        cos_out[i] = -(x * tx + y * ty + z * tz) / np.sqrt((x * x + y * y + z * z) * (tx * tx + ty * ty + tz * tz))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _finish(points, normals, valid, defined, sin_angle, incidence, sin_20, decoding, has_decoding, conf):
    """Drop pixels without a normal; confidence = sin(angle) / sin(20 deg) * incidence (* decoding),
    in float64 and clipped to [0, 1], as the array version computed it."""
    h, w = valid.shape
    for y in range(h):
        for x in range(w):
            if not (valid[y, x] and defined[y, x]):
                valid[y, x] = False
                conf[y, x] = 0.0
                for k in range(3):
                    points[y, x, k] = np.nan
                    normals[y, x, k] = 0.0
                continue
            q = np.float64(sin_angle[y, x]) / sin_20 * np.float64(incidence[y, x])
            if has_decoding:
                d = np.float64(decoding[y, x])
                q = q * (d if np.isnan(d) else min(max(d, 0.0), 1.0))
            conf[y, x] = np.float32(q if np.isnan(q) else min(max(q, 0.0), 1.0))
