"""Camera intrinsics from views of a calibration board, with the quality figures a user needs.

Detection per view (threaded: OpenCV releases the GIL), rejection of views whose board is not
found or blurred, OpenCV's ``calibrateCameraExtended`` (which gives the standard deviations of
the parameters), then iterative removal of outlier views (view RMS above ``outlier_factor``
times the median, worst first) and a coverage figure: the fraction of a 4x4 grid of image cells
that hold at least one corner of a used view.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from calibration.boards import (
    SHARPNESS_LIMIT_PX,
    Board,
    BoardDetection,
    CharucoBoard,
    board_sharpness,
)
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError

log = logging.getLogger(__name__)

_STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")


@dataclass(frozen=True)
class IntrinsicsOptions:
    """How to calibrate a camera.

    Attributes
    ----------
    dist_coefficients : int
        Distortion coefficients to fit: 4 (k1 k2 p1 p2), 5 (+ k3) or 8 (rational model).
    max_sharpness_px : float or None
        Reject checkerboard views whose edges are wider than this (None: no blur check).
    outlier_factor : float
        A view whose RMS exceeds this times the median view RMS (and ``outlier_min_px``) is left out.
    outlier_min_px : float
        Views below this RMS are never outliers (a very good median must not reject good views).
    min_views : int
        Fewest usable views (at least 3).
    min_coverage : float
        Below this fraction of covered 4x4 image cells, a hint says to add views near the edges.
    threads : int
        Detection threads.
    """

    dist_coefficients: int = 5
    max_sharpness_px: float | None = SHARPNESS_LIMIT_PX
    outlier_factor: float = 3.0
    outlier_min_px: float = 0.5
    min_views: int = 3
    min_coverage: float = 0.6
    threads: int = 2


@dataclass(eq=False)
class IntrinsicsResult:
    """A camera calibration and its quality.

    Attributes
    ----------
    camera : CameraModel
        With ``rms_px`` set.
    per_view_rms_px : dict
        View name -> reprojection RMS (px) of the views used.
    std : dict
        Parameter name (fx, fy, cx, cy, k1, ...) -> standard deviation.
    rejected : dict
        View name -> reason it was left out.
    coverage : float
        Fraction of a 4x4 grid of image cells holding corners.
    hint : str or None
        Advice when the coverage is poor.
    detections : dict
        View name -> :class:`BoardDetection` of the views used.
    camera_from_board : dict
        View name -> 4x4 pose of the board (board frame to camera frame) in the views used.
    board : Board or None
        The board as used (a ChArUco board's layout settled).
    """

    camera: CameraModel
    per_view_rms_px: dict[str, float]
    std: dict[str, float]
    rejected: dict[str, str]
    coverage: float
    hint: str | None
    detections: dict[str, BoardDetection] = field(default_factory=dict)
    camera_from_board: dict[str, np.ndarray] = field(default_factory=dict)
    board: Board | None = None

    @property
    def rms_px(self) -> float:
        return float(self.camera.rms_px)

    def quality(self) -> dict:
        """JSON-ready quality figures (``quality["camera"]`` of a rig calibration)."""
        return {"rms_px": self.rms_px, "views_used": len(self.per_view_rms_px),
                "per_view_rms_px": {k: round(v, 4) for k, v in self.per_view_rms_px.items()},
                "std": self.std, "rejected": dict(self.rejected), "coverage": round(self.coverage, 3),
                "hint": self.hint}


def _check_sizes(images: Sequence[tuple[str, np.ndarray]]) -> tuple[int, int]:
    sizes: dict[tuple[int, int], list[str]] = {}
    for name, img in images:
        sizes.setdefault(tuple(int(v) for v in np.asarray(img).shape[:2]), []).append(name)
    if len(sizes) > 1:
        common = max(sizes, key=lambda s: len(sizes[s]))
        odd = [f"{n} ({s[1]}x{s[0]})" for s, names in sizes.items() if s != common for n in names]
        raise ScannerError(f"the images differ in size: most are {common[1]}x{common[0]} but "
                           f"{', '.join(odd)} are not; calibrate each camera resolution separately")
    return next(iter(sizes))


def _detect_one(board: Board, name: str, image: np.ndarray, options: IntrinsicsOptions):
    det = board.detect(image)
    if det is None:
        return None, "board not found"
    if options.max_sharpness_px is not None:
        s = board_sharpness(image, board, det)
        if s is not None and s > options.max_sharpness_px:
            return det, f"blurred (sharpness {s:.1f} px > {options.max_sharpness_px:.1f})"
    return det, None


def detect_views(images: Sequence[tuple[str, np.ndarray]], board: Board, *,
                 options: IntrinsicsOptions) -> tuple[dict[str, BoardDetection], dict[str, str], Board]:
    """Detect the board in every view: ``(usable detections, rejected name -> reason, board)``.

    The returned board has its ChArUco layout settled (see :class:`CharucoBoard`).
    """
    with ThreadPoolExecutor(max_workers=max(1, options.threads)) as pool:
        found = list(pool.map(lambda item: _detect_one(board, item[0], item[1], options), images))
        if isinstance(board, CharucoBoard) and board.legacy is None:
            # one layout for all views: the one the views that can tell show most
            votes = [d.legacy_layout for d, _ in found if d is not None and d.legacy_layout is not None]
            board = replace(board, legacy=sum(votes) * 2 > len(votes) if votes else False)
            redo = [i for i, (d, _) in enumerate(found) if d is not None and d.legacy_layout is not board.legacy]
            log.info("ChArUco layout: %s (%d of %d deciding views); re-detecting %d view(s)",
                     "legacy" if board.legacy else "current", sum(v is board.legacy for v in votes), len(votes),
                     len(redo))
            for i, res in zip(redo, pool.map(lambda i: _detect_one(board, *images[i], options), redo)):
                found[i] = res
    usable, rejected = {}, {}
    for (name, _), (det, reason) in zip(images, found):
        if reason is None:
            usable[name] = det
        else:
            rejected[name] = reason
    return usable, rejected, board


def coverage_fraction(detections: Sequence[BoardDetection], shape: tuple[int, int], grid: int = 4) -> float:
    """Fraction of a ``grid`` x ``grid`` partition of the image holding at least one corner."""
    h, w = shape
    cells = np.zeros((grid, grid), bool)
    for d in detections:
        c = np.clip((d.image_points[:, 0] / w * grid).astype(int), 0, grid - 1)
        r = np.clip((d.image_points[:, 1] / h * grid).astype(int), 0, grid - 1)
        cells[r, c] = True
    return float(cells.mean())


def _flags(n: int) -> int:
    if n == 4:
        return cv2.CALIB_FIX_K3
    if n == 5:
        return 0
    if n == 8:
        return cv2.CALIB_RATIONAL_MODEL
    raise ValueError(f"dist_coefficients must be 4, 5 or 8, got {n}")


def _calibrate(dets: dict[str, BoardDetection], shape: tuple[int, int], n_dist: int):
    obj = [d.object_points.astype(np.float32) for d in dets.values()]
    img = [d.image_points.astype(np.float32).reshape(-1, 1, 2) for d in dets.values()]
    h, w = shape
    rms, k, dist, rvecs, tvecs, std_i, _, per_view = cv2.calibrateCameraExtended(
        obj, img, (w, h), None, None, flags=_flags(n_dist),
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))
    return (float(rms), k, dist.ravel()[:n_dist], rvecs, tvecs, np.asarray(std_i).ravel(),
            np.asarray(per_view).ravel())


def calibrate_camera(images: Sequence[tuple[str, np.ndarray]], board: Board, *,
                     options: IntrinsicsOptions = IntrinsicsOptions()) -> IntrinsicsResult:
    """Calibrate a pinhole camera with OpenCV's distortion model from views of ``board``.

    Parameters
    ----------
    images : sequence of (name, image)
        Views of the board (grey or BGR), all of one size; names (file names) label the results.
    board : Board
    options : IntrinsicsOptions

    Raises
    ------
    ScannerError
        Mixed image sizes (naming the odd files), or too few usable views (listing why each
        view was left out).
    """
    if not images:
        raise ScannerError("no calibration images given; pass image files, a folder or a glob")
    shape = _check_sizes(images)
    usable, rejected, board = detect_views(images, board, options=options)
    min_views = max(3, options.min_views)

    def too_few() -> ScannerError:
        why = "; ".join(f"{n}: {r}" for n, r in rejected.items()) or "none rejected"
        return ScannerError(f"only {len(usable)} usable view(s) of {len(images)} with board {board.spec} "
                            f"(need {min_views}); {why}; check the --board spec and take more sharp, "
                            f"well-lit views of the whole board")

    if len(usable) < min_views:
        raise too_few()
    while True:
        rms, k, dist, rvecs, tvecs, std_i, per_view = _calibrate(usable, shape, options.dist_coefficients)
        median = float(np.median(per_view))
        worst = int(np.argmax(per_view))
        limit = max(options.outlier_factor * median, options.outlier_min_px)
        if per_view[worst] <= limit or len(usable) <= min_views:
            break
        name = list(usable)[worst]
        rejected[name] = (f"outlier: view RMS {per_view[worst]:.2f} px > {options.outlier_factor:g}x "
                          f"median {median:.2f} px")
        log.info("leaving out %s: %s", name, rejected[name])
        del usable[name]
    names = list(usable)
    cov = coverage_fraction(list(usable.values()), shape)
    hint = None
    if cov < options.min_coverage:
        hint = (f"corners cover only {cov * 100:.0f}% of the image: add views with the board near the "
                f"corners and edges")
    n_std = 4 + dist.size
    std = {_STD_NAMES[i]: float(std_i[i]) for i in range(min(n_std, len(_STD_NAMES)))}
    h, w = shape
    camera = CameraModel(w, h, k, dist, rms_px=rms)
    poses = {}
    for n, rv, tv in zip(names, rvecs, tvecs):
        t = np.eye(4)
        t[:3, :3] = cv2.Rodrigues(rv)[0]
        t[:3, 3] = np.asarray(tv).ravel()
        poses[n] = t
    return IntrinsicsResult(camera, {n: float(e) for n, e in zip(names, per_view)}, std, rejected, cov, hint,
                            dict(usable), poses, board)
