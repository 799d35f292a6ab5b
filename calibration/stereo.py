"""A stereo pair from simultaneous views of a board: intrinsics per camera, then the pose between them.

Each camera is calibrated on its own with :func:`calibration.intrinsics.calibrate_camera`;
OpenCV's ``stereoCalibrateExtended`` then finds R, T (``right_from_camera``), E and F on the
corner ids both cameras saw in the views both kept, with the intrinsics fixed unless
``refine_intrinsics``. :func:`rectify` wraps ``stereoRectify`` and
``initUndistortRectifyMap`` and measures the vertical disparity left after rectification on
the calibration corners.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import PurePath

import cv2
import numpy as np

from calibration.boards import Board
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.frames import invert, make_transform
from calibration.intrinsics import IntrinsicsOptions, IntrinsicsResult, calibrate_camera
from calibration.rig_calibration import RigCalibration, StereoPair

log = logging.getLogger(__name__)

_MIN_COMMON_CORNERS = 6


@dataclass(frozen=True)
class StereoOptions:
    """How to calibrate a stereo pair.

    Attributes
    ----------
    intrinsics : IntrinsicsOptions
        For each camera's own calibration.
    refine_intrinsics : bool
        Let ``stereoCalibrate`` refine both cameras' intrinsics too (default: fixed).
    min_pairs : int
        Fewest views both cameras must have used.
    left_camera : CameraModel or None
        Known intrinsics of the left camera (e.g. a rig calibration's, refined with more data), used
        and kept fixed instead of those from the left images; the pose is then consistent with them.
    """

    intrinsics: IntrinsicsOptions = field(default_factory=IntrinsicsOptions)
    refine_intrinsics: bool = False
    min_pairs: int = 3
    left_camera: CameraModel | None = None


@dataclass(eq=False)
class StereoResult:
    """Two calibrated cameras and the pose between them, with quality figures."""

    left: IntrinsicsResult
    right: IntrinsicsResult
    left_camera: CameraModel
    right_camera: CameraModel
    R: np.ndarray
    T: np.ndarray
    E: np.ndarray
    F: np.ndarray
    rms_px: float
    per_pair_rms_px: dict[str, float]
    pairs: list[tuple[str, str]]
    corners: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    @property
    def right_from_camera(self) -> np.ndarray:
        return make_transform(self.R, self.T)

    def stereo_pair(self) -> StereoPair:
        return StereoPair(self.right_camera, self.right_from_camera, self.E, self.F)

    def quality(self, rectification: Rectification | None = None) -> dict:
        q = {"rms_px": self.rms_px, "pairs_used": len(self.per_pair_rms_px),
             "per_pair_rms_px": {k: round(v, 4) for k, v in self.per_pair_rms_px.items()},
             "baseline_m": float(np.linalg.norm(self.T)),
             "left": self.left.quality(), "right": self.right.quality()}
        if rectification is not None:
            q["rectified_vertical_disparity_rms_px"] = rectification.vertical_disparity_rms_px
            q["rectified_vertical_disparity_max_px"] = rectification.vertical_disparity_max_px
        return q

    def rig_calibration(self, rectification: Rectification | None = None) -> RigCalibration:
        rig = RigCalibration(camera=self.left_camera, source="estimated", stereo=self.stereo_pair())
        rig.quality["camera"] = self.left.quality()
        rig.quality["stereo"] = self.quality(rectification)
        return rig


@dataclass(eq=False)
class Rectification:
    """Rectifying rotations, projections and remap tables of a stereo pair (OpenCV's ``stereoRectify``)."""

    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    left_maps: tuple[np.ndarray, np.ndarray]
    right_maps: tuple[np.ndarray, np.ndarray]
    vertical_disparity_rms_px: float | None
    vertical_disparity_max_px: float | None

    @property
    def focal_px(self) -> float:
        """Focal length of both rectified cameras (pixels)."""
        return float(self.P1[0, 0])

    @property
    def baseline_m(self) -> float:
        """Distance between the two camera centres (the units of the calibration's translation)."""
        return float(abs(self.P2[0, 3] / self.P2[0, 0]))

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` of the rectified images."""
        return (int(self.left_maps[0].shape[1]), int(self.left_maps[0].shape[0]))

    def rectified_camera(self) -> CameraModel:
        """The rectified left camera: the intrinsics of ``P1``, no distortion."""
        w, h = self.size
        return CameraModel(w, h, np.array(self.P1[:3, :3], dtype=float), np.zeros(5))

    def camera_from_rectified(self) -> np.ndarray:
        """(4, 4) rectified left camera frame to the (unrectified) left camera frame."""
        return make_transform(np.asarray(self.R1, dtype=float).T, np.zeros(3))

    def remap(self, left: np.ndarray, right: np.ndarray, *, interpolation: int = cv2.INTER_LINEAR
              ) -> tuple[np.ndarray, np.ndarray]:
        """The rectified images of a raw pair."""
        return (cv2.remap(left, *self.left_maps, interpolation),
                cv2.remap(right, *self.right_maps, interpolation))


def _match(left: Sequence[tuple[str, np.ndarray]], right: Sequence[tuple[str, np.ndarray]]):
    lnames = [PurePath(n).name for n, _ in left]
    rnames = [PurePath(n).name for n, _ in right]
    if sorted(lnames) == sorted(rnames) and len(set(lnames)) == len(lnames):
        by = {PurePath(n).name: i for i, (n, _) in enumerate(right)}
        return [(i, by[PurePath(n).name]) for i, (n, _) in enumerate(left)]
    if len(left) != len(right):
        raise ScannerError(f"{len(left)} left and {len(right)} right images, and their file names do not match; "
                           f"give the same number of images for each camera, in the same order")
    return [(i, i) for i in range(len(left))]


def _initial_pose(lres: IntrinsicsResult, rres: IntrinsicsResult, pairs: list[tuple[str, str]]):
    """``right_from_camera`` guess: the median over pairs of the per-view board poses (OpenCV's own
    initialisation, from the first views only, can converge far off on partial ChArUco views)."""
    rvecs, tvecs = [], []
    for ln, rn in pairs:
        a, b = lres.camera_from_board.get(ln), rres.camera_from_board.get(rn)
        if a is not None and b is not None:
            x = b @ invert(a)
            rvecs.append(cv2.Rodrigues(x[:3, :3])[0].ravel())
            tvecs.append(x[:3, 3])
    if not rvecs:
        return np.eye(3), np.zeros((3, 1))
    r = cv2.Rodrigues(np.median(rvecs, axis=0).reshape(3, 1))[0]
    return r, np.median(tvecs, axis=0).reshape(3, 1)


def calibrate_stereo(left_images: Sequence[tuple[str, np.ndarray]], right_images: Sequence[tuple[str, np.ndarray]],
                     board: Board, *, options: StereoOptions = StereoOptions()) -> StereoResult:
    """Calibrate a stereo pair; pairs are matched by file name when both sides have the same names, else by order.

    Raises
    ------
    ScannerError
        Unmatched images, a camera that does not calibrate, or too few pairs seen by both.
    """
    matches = _match(left_images, right_images)
    lres = calibrate_camera(left_images, board, options=options.intrinsics)
    rres = calibrate_camera(right_images, lres.board, options=options.intrinsics)  # same ChArUco layout
    obj, pl, pr, names, pairs, corners = [], [], [], [], [], {}
    for i, j in matches:
        ln, rn = left_images[i][0], right_images[j][0]
        dl, dr = lres.detections.get(ln), rres.detections.get(rn)
        if dl is None or dr is None:
            continue
        common, il, ir = np.intersect1d(dl.ids, dr.ids, return_indices=True)
        if common.size < _MIN_COMMON_CORNERS:
            continue
        obj.append(dl.object_points[il].astype(np.float32))
        pl.append(dl.image_points[il].astype(np.float32).reshape(-1, 1, 2))
        pr.append(dr.image_points[ir].astype(np.float32).reshape(-1, 1, 2))
        names.append(ln)
        pairs.append((ln, rn))
        corners[ln] = (dl.image_points[il], dr.image_points[ir])
    if len(obj) < max(1, options.min_pairs):
        raise ScannerError(f"only {len(obj)} image pair(s) have the board in both cameras' usable views "
                           f"(need {options.min_pairs}); left rejected: {lres.rejected or 'none'}; right "
                           f"rejected: {rres.rejected or 'none'}; take more pairs with the whole board in both views")
    lc, rc = lres.camera, rres.camera
    if options.left_camera is not None:
        if options.left_camera.shape != lc.shape:
            raise ScannerError(f"the given left camera is {options.left_camera.width}x{options.left_camera.height} "
                               f"but the left images are {lc.width}x{lc.height}")
        lc = options.left_camera
    if (lc.width, lc.height) != (rc.width, rc.height):
        log.info("left %dx%d and right %dx%d cameras differ in size", lc.width, lc.height, rc.width, rc.height)
    r0, t0 = _initial_pose(lres, rres, pairs)
    refine = options.refine_intrinsics and options.left_camera is None
    flags = cv2.CALIB_USE_INTRINSIC_GUESS if refine else cv2.CALIB_FIX_INTRINSIC
    flags |= cv2.CALIB_USE_EXTRINSIC_GUESS
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    out = cv2.stereoCalibrateExtended(
        obj, pl, pr, lc.K.copy(), lc.dist.copy(), rc.K.copy(), rc.dist.copy(), (lc.width, lc.height),
        r0, t0, flags=flags, criteria=crit)
    rms, k1, d1, k2, d2, r, t, e, f = out[:9]
    per_view = out[11]
    left_cam = CameraModel(lc.width, lc.height, k1, np.ravel(d1)[: lc.dist.size], rms_px=lc.rms_px)
    right_cam = CameraModel(rc.width, rc.height, k2, np.ravel(d2)[: rc.dist.size], rms_px=rc.rms_px)
    per = {n: float(np.sqrt(np.mean(np.square(v)))) for n, v in zip(names, np.asarray(per_view).reshape(-1, 2))}
    return StereoResult(lres, rres, left_cam, right_cam, np.asarray(r), np.asarray(t).ravel(), np.asarray(e),
                        np.asarray(f), float(rms), per, pairs, corners)


def rectify_pair(left: CameraModel, pair: StereoPair, *, alpha: float = 0.0,
                 corners: Sequence[tuple[np.ndarray, np.ndarray]] = ()) -> Rectification:
    """Rectification of the camera ``left`` and the second camera of ``pair`` (e.g. from a rig
    calibration file), and the vertical disparity left on ``corners`` (pixel pairs), if given.

    Both rectified images have the left camera's size; disparities are ``x_left - x_right``
    (``CALIB_ZERO_DISPARITY``: both rectified cameras share their principal point).
    """
    rc = pair.right
    size = (left.width, left.height)
    r = np.asarray(pair.right_from_camera, dtype=float)
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(left.K, left.dist, rc.K, rc.dist, size, r[:3, :3],
                                                r[:3, 3].reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY,
                                                alpha=alpha)
    lm = cv2.initUndistortRectifyMap(left.K, left.dist, r1, p1, size, cv2.CV_32FC1)
    rm = cv2.initUndistortRectifyMap(rc.K, rc.dist, r2, p2, size, cv2.CV_32FC1)
    dy = []
    for pl, pr in corners:
        ul = cv2.undistortPoints(np.asarray(pl, np.float64).reshape(-1, 1, 2), left.K, left.dist, R=r1, P=p1)
        ur = cv2.undistortPoints(np.asarray(pr, np.float64).reshape(-1, 1, 2), rc.K, rc.dist, R=r2, P=p2)
        dy.append(ul.reshape(-1, 2)[:, 1] - ur.reshape(-1, 2)[:, 1])
    d = np.concatenate(dy) if dy else np.zeros(0)
    return Rectification(r1, r2, p1, p2, q, lm, rm,
                         float(np.sqrt(np.mean(d ** 2))) if d.size else None,
                         float(np.max(np.abs(d))) if d.size else None)


def rectification_of(left: CameraModel, right: CameraModel, r1: np.ndarray, r2: np.ndarray, rectified_k: np.ndarray,
                     baseline_m: float) -> Rectification:
    """The rectification a device applies itself (an OAK's StereoDepth), from its rectifying rotations
    ``r1``, ``r2`` (unrectified camera frame to rectified, OpenCV's convention), the intrinsics both
    rectified images share and the baseline: the same projections, disparity-to-depth matrix and remap
    tables that :func:`rectify_pair` would give for that choice (disparities ``x_left - x_right``, one
    principal point)."""
    k = np.asarray(rectified_k, dtype=float)
    if not baseline_m > 0:
        raise ScannerError(f"the stereo baseline must be positive, got {baseline_m} m")
    f, cx, cy = k[0, 0], k[0, 2], k[1, 2]
    p1 = np.hstack([k, np.zeros((3, 1))])
    p2 = p1.copy()
    p2[0, 3] = -f * baseline_m
    q = np.array([[1.0, 0, 0, -cx], [0, 1, 0, -cy], [0, 0, 0, f], [0, 0, 1.0 / baseline_m, 0]])
    size = (left.width, left.height)
    lm = cv2.initUndistortRectifyMap(left.K, left.dist, np.asarray(r1, float), k, size, cv2.CV_32FC1)
    rm = cv2.initUndistortRectifyMap(right.K, right.dist, np.asarray(r2, float), k, size, cv2.CV_32FC1)
    return Rectification(np.asarray(r1, float), np.asarray(r2, float), p1, p2, q, lm, rm, None, None)


def rectify(result: StereoResult, *, alpha: float = 0.0) -> Rectification:
    """Rectification of a calibrated pair and its remaining vertical disparity on the calibration corners."""
    return rectify_pair(result.left_camera, result.stereo_pair(), alpha=alpha, corners=list(result.corners.values()))
