"""Laser-plane calibration: a laser line on a calibration board at several poses gives the laser's plane.

For each view the board's pose comes from its detected corners (``cv2.solvePnP``
with the calibrated camera); the laser stripe's pixels on the board (found by
the caller: the stripe finder lives in :mod:`scanner.decoding.laser_stripe`) are
back-projected along their undistorted camera rays onto the board's plane
``z = 0``, giving camera-frame points on the laser sheet. With the board at
several poses those points span the plane; it is fitted robustly (RANSAC on
point triples, then least squares (SVD) on the inliers, twice) and reported
with its RMS residual in mm.

Convention: the plane is ``normal . x = distance_m`` in the camera frame with a
unit normal oriented so that ``distance_m >= 0`` (from the camera centre
towards the plane). RANSAC is hand-written (a few lines) because OpenCV has no
robust plane fit and Open3D's ``segment_plane`` would pull Open3D into the
calibration layer.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calibration.boards import BoardDetection
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.rig_calibration import LaserPlane


@dataclass(frozen=True)
class LaserPlaneOptions:
    """Options of :func:`fit_laser_plane`.

    Attributes
    ----------
    inlier_m : float
        RANSAC inlier distance from the plane.
    iterations : int
        RANSAC samples.
    min_points : int
        Fewest inliers a plane needs.
    min_views : int
        Fewest views (board poses) with stripe points: one pose gives a line, not a plane.
    seed : int
    """

    inlier_m: float = 0.0015
    iterations: int = 400
    min_points: int = 30
    min_views: int = 2
    seed: int = 0


@dataclass(frozen=True, eq=False)
class LaserPlaneFit:
    """A fitted laser plane and how well it fits.

    Attributes
    ----------
    plane : LaserPlane
        With ``residual_mm`` the RMS distance of the inliers.
    points : (N, 3) array
        All camera-frame points used (inliers and outliers).
    inliers : (N,) bool
    view_counts : dict of str to int
        Inlier points per view.
    """

    plane: LaserPlane
    points: np.ndarray
    inliers: np.ndarray
    view_counts: dict

    @property
    def residual_mm(self) -> float:
        return float(self.plane.residual_mm)

    def quality(self) -> dict:
        return {"residual_mm": self.residual_mm, "points": len(self.points),
                "inliers": int(self.inliers.sum()), "views": len([v for v in self.view_counts.values() if v]),
                "per_view_inliers": dict(self.view_counts)}


def board_pose(camera: CameraModel, detection: BoardDetection) -> np.ndarray | None:
    """``camera_from_board`` (4, 4) from detected corners, or None if the pose cannot be solved."""
    if len(detection) < 4:
        return None
    ok, rvec, tvec = cv2.solvePnP(detection.object_points.astype(np.float64),
                                  detection.image_points.astype(np.float64), camera.K, camera.dist,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(detection.object_points.astype(np.float64),
                                      detection.image_points.astype(np.float64), camera.K, camera.dist, rvec, tvec)
    t = np.eye(4)
    t[:3, :3] = cv2.Rodrigues(rvec)[0]
    t[:3, 3] = tvec.ravel()
    return t


def board_region(camera: CameraModel, camera_from_board: np.ndarray, x_range_m: tuple[float, float],
                 y_range_m: tuple[float, float]) -> np.ndarray:
    """(H, W) bool mask of the board rectangle ``x_range_m`` x ``y_range_m`` (board frame, z = 0) in the image."""
    (x0, x1), (y0, y1) = x_range_m, y_range_m
    n = 16       # points per edge: the outline bends under lens distortion
    s = np.linspace(0.0, 1.0, n, endpoint=False)
    outline = np.concatenate([
        np.column_stack([x0 + (x1 - x0) * s, np.full(n, y0)]), np.column_stack([np.full(n, x1), y0 + (y1 - y0) * s]),
        np.column_stack([x1 - (x1 - x0) * s, np.full(n, y1)]), np.column_stack([np.full(n, x0), y1 - (y1 - y0) * s])])
    pts = np.column_stack([outline, np.zeros(len(outline))])
    cam_pts = pts @ camera_from_board[:3, :3].T + camera_from_board[:3, 3]
    mask = np.zeros(camera.shape, np.uint8)
    if np.any(cam_pts[:, 2] <= 0):
        return mask.astype(bool)
    pix, _ = camera.project(cam_pts)
    cv2.fillPoly(mask, [np.round(pix).astype(np.int32)], 1)
    return mask.astype(bool)


def points_on_board(camera: CameraModel, camera_from_board: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) where the rays of ``pixels`` ``(x, y)`` (N, 2) meet the board plane z = 0."""
    pix = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    if len(pix) == 0:
        return np.zeros((0, 3))
    rays = np.column_stack([camera.undistort_pixels(pix), np.ones(len(pix))])
    n = camera_from_board[:3, 2]                  # board +z in the camera frame
    d = float(n @ camera_from_board[:3, 3])
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = d / (rays @ n)
    pts = lam[:, None] * rays
    pts[~(lam > 0)] = np.nan
    return pts


def _plane_lsq(points: np.ndarray) -> tuple[np.ndarray, float]:
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    n = vt[2]
    d = float(n @ c)
    return (n, d) if d >= 0 else (-n, -d)


def fit_laser_plane(points: np.ndarray, *, view_ids: np.ndarray | None = None,
                    view_names: list[str] | None = None,
                    options: LaserPlaneOptions = LaserPlaneOptions()) -> LaserPlaneFit:
    """Fit a plane robustly to camera-frame points on a laser sheet.

    Parameters
    ----------
    points : (N, 3) array
    view_ids : (N,) int array, optional
        Which view each point came from (for the per-view counts and the view check).
    view_names : list of str, optional
        Names of the views ``view_ids`` index.

    Raises
    ------
    ScannerError
        Too few points or views, or no plane with enough inliers.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    keep = np.all(np.isfinite(p), axis=1)
    p = p[keep]
    ids = np.zeros(len(p), int) if view_ids is None else np.asarray(view_ids)[keep]
    names = view_names or [str(i) for i in range(int(ids.max(initial=0)) + 1)]
    n_views = len(np.unique(ids)) if len(ids) else 0
    if len(p) < options.min_points or (view_ids is not None and n_views < options.min_views):
        raise ScannerError(f"laser plane: only {len(p)} stripe points on the board in {n_views} view(s); need "
                           f"{options.min_points} in at least {options.min_views} board poses: check that the "
                           f"laser line crosses the board and the board is found in each image")
    rng = np.random.default_rng(options.seed)
    best, best_count = None, -1
    for _ in range(options.iterations):
        a, b, c = p[rng.choice(len(p), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            continue
        n /= norm
        count = int((np.abs((p - a) @ n) <= options.inlier_m).sum())
        if count > best_count:
            best, best_count = (n, float(n @ a)), count
    if best is None:
        raise ScannerError("laser plane: the stripe points are collinear; use board poses at different "
                           "depths and tilts")
    n, d = best
    inliers = np.abs(p @ n - d) <= options.inlier_m
    for _ in range(2):
        if inliers.sum() < 3:
            break
        n, d = _plane_lsq(p[inliers])
        inliers = np.abs(p @ n - d) <= options.inlier_m
    if inliers.sum() < options.min_points:
        raise ScannerError(f"laser plane: only {int(inliers.sum())} of {len(p)} points fit one plane within "
                           f"{options.inlier_m * 1000:.1f} mm; is the camera calibration right, and is the line "
                           f"found on the board (not on the background)?")
    residual_mm = float(np.sqrt(np.mean((p[inliers] @ n - d) ** 2)) * 1000.0)
    counts = {names[i] if i < len(names) else str(i): int((inliers & (ids == i)).sum()) for i in np.unique(ids)}
    return LaserPlaneFit(LaserPlane(n, d, residual_mm), p, inliers, counts)


def plane_angle_deg(a: LaserPlane, b: LaserPlane) -> float:
    """Angle between two planes' normals (ignoring their orientation), degrees."""
    na = np.asarray(a.normal, float) / np.linalg.norm(a.normal)
    nb = np.asarray(b.normal, float) / np.linalg.norm(b.normal)
    return float(np.degrees(np.arccos(np.clip(abs(na @ nb), 0.0, 1.0))))


def plane_from_coefficients(coefficients: np.ndarray) -> LaserPlane:
    """The plane ``a x + b y + c z + d = 0`` (e.g. another tool's ``LaserPlane.npy``) in this convention."""
    a, b, c, d = (float(v) for v in np.asarray(coefficients, dtype=float).ravel()[:4])
    n = np.array([a, b, c])
    norm = np.linalg.norm(n)
    n, dist = n / norm, -d / norm
    return LaserPlane(n, dist) if dist >= 0 else LaserPlane(-n, -dist)
