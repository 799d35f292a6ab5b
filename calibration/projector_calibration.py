"""Projector intrinsics and camera-projector extrinsics from a board seen under coded light.

The projector is calibrated as an inverse camera (Moreno & Taubin 2012, "Simple, accurate, and
robust projector-camera calibration"): in every pose the board's corners are found in the camera
image, and the structured-light decoding gives, per camera pixel, the projector column and row
that lit it. Each corner is carried into projector coordinates through a *local homography*:
the board is a plane, so near a corner the camera-to-projector map is a homography up to the
(slowly varying) lens distortion of both devices. The homography is fitted robustly
(``cv2.findHomography`` by least squares, refitted without the outliers) to the decoded
correspondences of the valid pixels in a window of +-``window_px`` around the corner, and
applied to the corner's sub-pixel camera position.

Window: by default +-0.75 of the local corner spacing in the image (clipped to 4..40 px). That
reaches halfway into the four squares around the corner, so it holds the two white squares even
where the black ones do not decode (little light comes back from black print), it averages
hundreds of decoded pixels (the stripe-edge decoding is noisy at the 0.1 px level per pixel),
and it is small enough that lens distortion across it is far below that noise. A corner whose
window is not surrounded by valid pixels (valid pixels on both sides of the corner in x and in
y, and at least ``min_valid_fraction`` of the window) is dropped: it would be extrapolated.

Then OpenCV does the rest: ``cv2.calibrateCameraExtended`` for the projector's intrinsics (with
standard deviations) from board points vs projector points, and ``cv2.stereoCalibrateExtended``
for ``projector_from_camera`` (camera and projector intrinsics fixed, or refined jointly), with
per-pose reprojection errors for both devices. Decoding is the caller's business (this package
must not import ``scanner``): it passes float projector maps, NaN where invalid.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from calibration import frames
from calibration.boards import BoardDetection
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError

log = logging.getLogger(__name__)

_STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)


@dataclass(frozen=True)
class ProjectorCalibrationOptions:
    """How to calibrate a projector against a calibrated camera.

    Attributes
    ----------
    window_px : int or None
        Half-width of the local-homography window in camera pixels; None: 0.75 of the local
        corner spacing, clipped to [4, 40].
    min_valid_fraction : float
        Fewest decoded pixels in a corner's window, as a fraction of the window.
    outlier_threshold_px : float
        Inlier threshold of the local homography (projector pixels; at least 3x the median
        residual is always kept).
    dist_coefficients : int
        Projector distortion coefficients: 4, 5 or 8.
    refine_intrinsics : bool
        Refine both devices' intrinsics in the stereo step, starting from the camera's and the
        projector-only calibration (False: keep them fixed). Refining is better: the stereo
        constraint ties every projector pose to the camera's, which pins the projector's principal
        point far better than its own, partial, views of the board.
    min_views : int
        Fewest poses with enough corners in the projector.
    min_corners : int
        Fewest corners a pose must keep in the projector to be used.
    """

    window_px: int | None = None
    min_valid_fraction: float = 0.25
    outlier_threshold_px: float = 1.0
    dist_coefficients: int = 5
    refine_intrinsics: bool = True
    min_views: int = 3
    min_corners: int = 8


@dataclass(frozen=True, eq=False)
class ProjectorView:
    """One pose of the board: its detection in the camera and the decoded projector maps.

    Attributes
    ----------
    name : str
    detection : BoardDetection
        The board's corners in the camera image.
    projector_x, projector_y : (H, W) float arrays
        Decoded projector column / row per camera pixel (pixel-centre convention), NaN invalid.
    """

    name: str
    detection: BoardDetection
    projector_x: np.ndarray
    projector_y: np.ndarray


@dataclass(eq=False)
class ProjectorCalibrationResult:
    """Projector intrinsics, camera-projector extrinsics and their quality.

    Attributes
    ----------
    projector : CameraModel
        With ``rms_px`` (of the projector-only calibration).
    camera : CameraModel
        The camera model used (refined if ``refine_intrinsics``).
    camera_from_projector : (4, 4) array
    projector_rms_px : float
        Reprojection RMS of the projector-only calibration.
    stereo_rms_px : float
        RMS of the joint (stereo) fit over both devices.
    per_view_rms_px : dict
        Pose name -> ``{"camera": rms, "projector": rms}`` of the stereo fit.
    std : dict
        Projector parameter -> standard deviation.
    corners : dict
        Pose name -> ``(ids, projector_points)`` of the corners carried into the projector.
    rejected : dict
        Pose name -> why it was left out.
    """

    projector: CameraModel
    camera: CameraModel
    camera_from_projector: np.ndarray
    projector_rms_px: float
    stereo_rms_px: float
    per_view_rms_px: dict[str, dict[str, float]]
    std: dict[str, float]
    corners: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    rejected: dict[str, str] = field(default_factory=dict)

    def quality(self) -> dict:
        """JSON-ready figures (``quality["projector"]`` of a rig calibration)."""
        r = self.camera_from_projector
        return {"rms_px": self.projector_rms_px, "stereo_rms_px": self.stereo_rms_px,
                "views_used": len(self.per_view_rms_px),
                "per_view_rms_px": {k: {d: round(e, 4) for d, e in v.items()}
                                    for k, v in self.per_view_rms_px.items()},
                "std": self.std, "rejected": dict(self.rejected),
                "corners_per_view": {k: len(v[0]) for k, v in self.corners.items()},
                "baseline_mm": float(np.linalg.norm(r[:3, 3]) * 1000.0)}


def _window_for(points: np.ndarray, options: ProjectorCalibrationOptions) -> np.ndarray:
    """Half-window (px) per corner: fixed, or 0.75 of the distance to the nearest other corner."""
    if options.window_px is not None:
        return np.full(len(points), int(options.window_px))
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    np.fill_diagonal(d, np.inf)
    spacing = d.min(axis=1) if len(points) > 1 else np.full(len(points), 20.0)
    return np.clip(np.round(0.75 * spacing), 4, 40).astype(int)


def corners_in_projector(detection: BoardDetection, projector_x: np.ndarray, projector_y: np.ndarray, *,
                         options: ProjectorCalibrationOptions = ProjectorCalibrationOptions()
                         ) -> tuple[np.ndarray, np.ndarray, dict[int, str]]:
    """Carry a detection's corners into projector coordinates by local homographies.

    Returns
    -------
    ok : (N,) bool
        Corners that were carried over.
    projector_points : (N, 2) float64
        Their projector ``(x, y)``, NaN where not ``ok``.
    reasons : dict
        Corner id -> why it was dropped.
    """
    px = np.asarray(projector_x, dtype=np.float64)
    py = np.asarray(projector_y, dtype=np.float64)
    if px.shape != py.shape or px.ndim != 2:
        raise ScannerError(f"projector maps must be two (H, W) arrays of one shape, got {px.shape} and "
                           f"{py.shape}; pass the decoded column and row maps of the pose")
    h, w = px.shape
    valid = np.isfinite(px) & np.isfinite(py)
    pts = np.asarray(detection.image_points, dtype=np.float64)
    half = _window_for(pts, options)
    out = np.full((len(pts), 2), np.nan)
    ok = np.zeros(len(pts), bool)
    reasons: dict[int, str] = {}
    for k, ((x, y), r) in enumerate(zip(pts, half)):
        cid = int(detection.ids[k])
        x0, x1 = int(np.floor(x)) - r, int(np.ceil(x)) + r + 1
        y0, y1 = int(np.floor(y)) - r, int(np.ceil(y)) + r + 1
        if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
            reasons[cid] = "window leaves the image"
            continue
        m = valid[y0:y1, x0:x1]
        if m.sum() < max(8, options.min_valid_fraction * m.size):
            reasons[cid] = f"only {int(m.sum())} of {m.size} pixels decoded in its window"
            continue
        ys, xs = np.nonzero(m)
        xs = xs + x0
        ys = ys + y0
        margin = 0.25 * r
        if not (xs.min() < x - margin and xs.max() > x + margin and ys.min() < y - margin and ys.max() > y + margin):
            reasons[cid] = "decoded pixels do not surround it"
            continue
        src = np.stack([xs, ys], axis=1).astype(np.float64)
        dst = np.stack([px[ys, xs], py[ys, xs]], axis=1)
        hmat, inl = _robust_homography(src, dst, options.outlier_threshold_px)
        if hmat is None or inl < max(8, 0.5 * len(src)):
            reasons[cid] = "no consistent homography (decoding too noisy)"
            continue
        q = hmat @ np.array([x, y, 1.0])
        out[k] = q[:2] / q[2]
        ok[k] = True
    return ok, out, reasons


def _robust_homography(src: np.ndarray, dst: np.ndarray, threshold_px: float) -> tuple[np.ndarray | None, int]:
    """Least-squares homography, refitted twice without the points beyond ``threshold_px``.

    The decoded correspondences are dense and mostly right (a wrong Gray bit throws a pixel far
    off), so trimming the least-squares fit finds the inliers as RANSAC would, at a tenth of
    its cost over hundreds of corners.
    """
    keep = np.ones(len(src), bool)
    hmat = None
    for _ in range(3):
        if keep.sum() < 8:
            return None, 0
        hmat, _ = cv2.findHomography(src[keep], dst[keep], 0)
        if hmat is None:
            return None, 0
        p = src @ hmat[:, :2].T + hmat[:, 2]
        err = np.linalg.norm(p[:, :2] / p[:, 2:3] - dst, axis=1)
        new = err < max(threshold_px, 3.0 * float(np.median(err[keep])))
        if np.array_equal(new, keep):
            break
        keep = new
    return hmat, int(keep.sum())


def _flags(n: int) -> int:
    return {4: cv2.CALIB_FIX_K3, 5: 0, 8: cv2.CALIB_RATIONAL_MODEL}[n]


def calibrate_projector(views: Sequence[ProjectorView], camera: CameraModel, projector_size: tuple[int, int], *,
                        options: ProjectorCalibrationOptions = ProjectorCalibrationOptions()
                        ) -> ProjectorCalibrationResult:
    """Calibrate the projector and its pose from coded-light views of a board.

    Parameters
    ----------
    views : sequence of ProjectorView
        One per board pose (a None-free list: poses where the board was not found in the camera
        are the caller's to report).
    camera : CameraModel
        The calibrated camera.
    projector_size : (width, height)
        Projector resolution.
    options : ProjectorCalibrationOptions

    Raises
    ------
    ScannerError
        Too few poses keep enough corners in the projector (the message lists why each was
        left out), or the maps do not match the camera's size.
    """
    if options.dist_coefficients not in (4, 5, 8):
        raise ValueError(f"dist_coefficients must be 4, 5 or 8, got {options.dist_coefficients}")
    pw, ph = (int(v) for v in projector_size)
    obj, cam_pts, proj_pts, names = [], [], [], []
    corners: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    rejected: dict[str, str] = {}
    for v in views:
        if tuple(np.asarray(v.projector_x).shape) != camera.shape:
            raise ScannerError(f"pose {v.name}: projector maps are {np.asarray(v.projector_x).shape}, the camera "
                               f"is {camera.shape}; decode at the camera's full resolution")
        ok, pp, reasons = corners_in_projector(v.detection, v.projector_x, v.projector_y, options=options)
        inside = ok & (pp[:, 0] >= -0.5) & (pp[:, 0] <= pw - 0.5) & (pp[:, 1] >= -0.5) & (pp[:, 1] <= ph - 0.5)
        if inside.sum() < options.min_corners:
            common = max(set(reasons.values()), key=list(reasons.values()).count) if reasons else "outside"
            rejected[v.name] = (f"only {int(inside.sum())} of {len(ok)} corners seen by the projector "
                                f"(most common reason: {common})")
            continue
        if (~ok).any():
            log.info("pose %s: %d corners dropped", v.name, int((~ok).sum()))
        obj.append(v.detection.object_points[inside].astype(np.float32))
        cam_pts.append(v.detection.image_points[inside].astype(np.float32).reshape(-1, 1, 2))
        proj_pts.append(pp[inside].astype(np.float32).reshape(-1, 1, 2))
        names.append(v.name)
        corners[v.name] = (np.asarray(v.detection.ids)[inside], pp[inside])
    min_views = max(3, options.min_views)
    if len(names) < min_views:
        why = "; ".join(f"{n}: {r}" for n, r in rejected.items()) or "no poses given"
        raise ScannerError(f"only {len(names)} usable projector pose(s) of {len(views)} (need {min_views}); "
                           f"{why}; hold the board where the projector lights all of it and capture more poses")
    n = options.dist_coefficients
    rms_p, kp, dp, _, _, std_i, _, _ = cv2.calibrateCameraExtended(
        obj, proj_pts, (pw, ph), None, None, flags=_flags(n), criteria=_CRITERIA)
    dp = np.asarray(dp).ravel()[:n]
    std_i = np.asarray(std_i).ravel()
    std = {_STD_NAMES[i]: float(std_i[i]) for i in range(min(4 + n, len(_STD_NAMES)))}
    flags = cv2.CALIB_FIX_INTRINSIC if not options.refine_intrinsics else \
        cv2.CALIB_USE_INTRINSIC_GUESS | _flags(n) | (_flags(camera.dist.size) if camera.dist.size in (4, 8) else 0)
    k1, d1 = camera.K.copy(), camera.dist.copy()
    rms_s, k1, d1, kp2, dp2, r, t, _, _, _, _, per_view = cv2.stereoCalibrateExtended(
        obj, cam_pts, proj_pts, k1, d1, kp.copy(), dp.copy(), (camera.width, camera.height), None, None,
        flags=flags, criteria=_CRITERIA)
    if options.refine_intrinsics:
        kp, dp = kp2, np.asarray(dp2).ravel()[:n]
        camera = CameraModel(camera.width, camera.height, k1, np.asarray(d1).ravel()[:camera.dist.size],
                             rms_px=camera.rms_px)
    projector_from_camera = frames.make_transform(np.asarray(r), np.asarray(t).ravel())
    per_view = np.asarray(per_view).reshape(-1, 2)
    projector = CameraModel(pw, ph, kp, dp, rms_px=float(rms_p))
    return ProjectorCalibrationResult(
        projector=projector, camera=camera, camera_from_projector=frames.invert(projector_from_camera),
        projector_rms_px=float(rms_p), stereo_rms_px=float(rms_s),
        per_view_rms_px={nm: {"camera": float(e[0]), "projector": float(e[1])} for nm, e in zip(names, per_view)},
        std=std, corners=corners, rejected=rejected)
