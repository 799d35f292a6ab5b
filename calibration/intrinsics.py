"""Camera intrinsics from views of a calibration board, with the quality figures a user needs.

Detection per view (threaded: OpenCV releases the GIL), OpenCV's ``calibrateCameraExtended``
(which gives the standard deviations of the parameters), then iterative removal of outlier views,
worst first, by robust statistics of their reprojection residuals; a coverage figure (the
fraction of a 4x4 grid of image cells holding at least one corner of a used view) and the
residual field (the mean reprojection residual per image cell: the part a lens model leaves
systematically, as against the detection noise). A checkerboard's (or a fully seen ChArUco
board's) true shape can be estimated with the camera (``refine_board``, ``scanner calibrate camera
--refine-board``): on the 27 real webcam views of the desktop turntable the board turns out 1 mm
from flat, the RMS drops from 0.140 px to 0.096 px and the residual field's structure goes.

Soft lenses. A blurred view is not a bad view: its corners are noisier, not wrong. So blur does
not reject a view (``max_sharpness_px`` is off unless asked for); instead each checkerboard
view's edge width (``cv2.estimateChessboardSharpness``) widens its corner refinement window
(to 1.5 edge widths, at most 0.45 of the corner spacing) and scales what residual is expected
of it: corner noise grows about as the square root of the edge width (Cramer-Rao for a blurred
edge), so a view's RMS is judged after dividing by ``sqrt(its width / the median width)``. A
view is an outlier when that normalised RMS exceeds both ``outlier_factor`` times the median and
the median plus ``outlier_sigmas`` robust standard deviations (1.4826 MAD), and its RMS is above
``outlier_min_px``; every view left out is logged with its reason. The parameters' standard
deviations come from the residuals, so they grow with blur instead of the run failing.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from calibration.boards import (
    Board,
    BoardDetection,
    CharucoBoard,
    CheckerBoard,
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
        Reject checkerboard views whose edges are wider than this (None, the default: blur never
        rejects a view; it widens the corner window and the residual expected of the view).
    outlier_factor : float
        A view is an outlier only if its (sharpness-normalised) RMS exceeds this times the median.
    outlier_sigmas : float
        ... and the median plus this many robust standard deviations (1.4826 MAD) of the views' RMS.
    outlier_min_px : float
        Views below this RMS are never outliers (a very good median must not reject good views).
    refine_board : bool
        Also estimate the board's true shape (OpenCV's object-releasing calibration,
        ``calibrateCameraRO``, Strobl and Hirzinger 2011) when every view shows every corner and
        there are ``min_refine_views``: a printed board is neither flat nor printed exactly. The
        first row's end corners keep their given distance (the measured square sets the scale).
        Off by default: with ten views of a flat synthetic board it moves the principal point by
        about a pixel (the released points trade off against it), and the projector calibration
        of a session needs a planar board.
    min_refine_views : int
    min_views : int
        Fewest usable views (at least 3).
    min_coverage : float
        Below this fraction of covered 4x4 image cells, a hint says to add views near the edges.
    threads : int
        Detection threads.
    """

    dist_coefficients: int = 5
    max_sharpness_px: float | None = None
    outlier_factor: float = 3.0
    outlier_sigmas: float = 5.0
    outlier_min_px: float = 0.5
    refine_board: bool = False
    min_refine_views: int = 6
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
    sharpness_px : dict
        View name -> edge width (px, 10%..90% rise) of the checkerboard views where it is measurable.
    residual_field : ResidualField or None
        The mean residual per image cell of the final fit.
    board_points : (N, 3) array or None
        The board's corners as estimated (``refine_board``), by corner id, in the board frame;
        None if the board was taken as designed. ``detections`` carry them as their object points.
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
    sharpness_px: dict[str, float] = field(default_factory=dict)
    residual_field: ResidualField | None = None
    board_points: np.ndarray | None = None

    @property
    def rms_px(self) -> float:
        return float(self.camera.rms_px)

    def board_flatness_mm(self) -> float | None:
        """Peak-to-peak distance (mm) of the estimated corners from their best plane (None: not estimated)."""
        if self.board_points is None:
            return None
        p = self.board_points - self.board_points.mean(axis=0)
        normal = np.linalg.svd(p, full_matrices=False)[2][-1]
        d = p @ normal
        return float((d.max() - d.min()) * 1000.0)

    def quality(self) -> dict:
        """JSON-ready quality figures (``quality["camera"]`` of a rig calibration)."""
        flatness = self.board_flatness_mm()
        return {"rms_px": self.rms_px, "views_used": len(self.per_view_rms_px),
                "per_view_rms_px": {k: round(v, 4) for k, v in self.per_view_rms_px.items()},
                "std": self.std, "rejected": dict(self.rejected), "coverage": round(self.coverage, 3),
                "hint": self.hint, "sharpness_px": {k: round(v, 3) for k, v in self.sharpness_px.items()},
                "residual_field": None if self.residual_field is None else self.residual_field.to_dict(),
                "board_refined": self.board_points is not None,
                "board_flatness_mm": None if flatness is None else round(flatness, 4)}


@dataclass(frozen=True, eq=False)
class ResidualField:
    """Reprojection residuals (detected minus model, px) averaged per cell of a grid over the image.

    A lens the model fits leaves cells whose means are noise (about ``rms_px / sqrt(count)``);
    one it does not fit (higher-order or thin-prism distortion, a soft corner of the lens) leaves
    a structured field. ``systematic_rms_px`` is the corner-weighted RMS of the cell means,
    ``noise_rms_px`` what pure noise would give them.

    Attributes
    ----------
    grid : (columns, rows)
    mean_px : (rows, columns, 2) float
        Mean residual per cell (NaN where no corner fell).
    count : (rows, columns) int
    rms_px, systematic_rms_px, noise_rms_px : float
    """

    grid: tuple[int, int]
    mean_px: np.ndarray
    count: np.ndarray
    rms_px: float
    systematic_rms_px: float
    noise_rms_px: float

    def to_dict(self) -> dict:
        return {"grid": list(self.grid), "rms_px": round(self.rms_px, 4),
                "systematic_rms_px": round(self.systematic_rms_px, 4), "noise_rms_px": round(self.noise_rms_px, 4),
                "mean_px": [[None if not c else [round(float(v), 4) for v in m] for m, c in zip(row_m, row_c)]
                            for row_m, row_c in zip(self.mean_px, self.count)],
                "count": self.count.tolist()}


def residual_field(points_px: np.ndarray, residuals_px: np.ndarray, shape: tuple[int, int], *,
                   grid: tuple[int, int] = (8, 6)) -> ResidualField:
    """Bin residuals (N, 2) at image points (N, 2) into a ``grid`` (columns, rows) over an image of ``shape``."""
    h, w = shape
    cols, rows = grid
    c = np.clip((points_px[:, 0] / w * cols).astype(int), 0, cols - 1)
    r = np.clip((points_px[:, 1] / h * rows).astype(int), 0, rows - 1)
    cell = r * cols + c
    count = np.bincount(cell, minlength=rows * cols)
    sums = np.stack([np.bincount(cell, weights=residuals_px[:, k], minlength=rows * cols) for k in (0, 1)], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = sums / count[:, None]
    rms = float(np.sqrt(np.mean(np.sum(residuals_px**2, axis=1)))) if len(residuals_px) else 0.0
    used = count > 0
    systematic = float(np.sqrt(np.sum(count[used] * np.sum(mean[used] ** 2, axis=1)) / max(count.sum(), 1)))
    noise = rms * float(np.sqrt(used.sum() / max(count.sum(), 1)))
    return ResidualField((cols, rows), mean.reshape(rows, cols, 2), count.reshape(rows, cols), rms, systematic, noise)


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
    """``(detection, reason left out or None, sharpness px or None)`` of one view."""
    det = board.detect(image)
    if det is None:
        return None, "board not found", None
    s = board_sharpness(image, board, det)
    if s is not None and options.max_sharpness_px is not None and s > options.max_sharpness_px:
        return det, f"blurred (sharpness {s:.1f} px > {options.max_sharpness_px:.1f})", s
    if s is not None and isinstance(board, CheckerBoard):
        det = board.refine(image, det, min_window_px=1.5 * s)      # a soft view: a wider window
    return det, None, s


def detect_views(images: Sequence[tuple[str, np.ndarray]], board: Board, *, options: IntrinsicsOptions,
                 sharpness: dict[str, float] | None = None
                 ) -> tuple[dict[str, BoardDetection], dict[str, str], Board]:
    """Detect the board in every view: ``(usable detections, rejected name -> reason, board)``.

    The returned board has its ChArUco layout settled (see :class:`CharucoBoard`); the views'
    measurable sharpness goes into ``sharpness`` when given.
    """
    with ThreadPoolExecutor(max_workers=max(1, options.threads)) as pool:
        found = list(pool.map(lambda item: _detect_one(board, item[0], item[1], options), images))
        if isinstance(board, CharucoBoard) and board.legacy is None:
            # one layout for all views: the one the views that can tell show most
            votes = [d.legacy_layout for d, _, _ in found if d is not None and d.legacy_layout is not None]
            board = replace(board, legacy=sum(votes) * 2 > len(votes) if votes else False)
            redo = [i for i, (d, _, _) in enumerate(found) if d is not None and d.legacy_layout is not board.legacy]
            log.info("ChArUco layout: %s (%d of %d deciding views); re-detecting %d view(s)",
                     "legacy" if board.legacy else "current", sum(v is board.legacy for v in votes), len(votes),
                     len(redo))
            for i, res in zip(redo, pool.map(lambda i: _detect_one(board, *images[i], options), redo)):
                found[i] = res
    usable, rejected = {}, {}
    for (name, _), (det, reason, s) in zip(images, found):
        if reason is None:
            usable[name] = det
        else:
            rejected[name] = reason
        if s is not None and sharpness is not None:
            sharpness[name] = float(s)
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


def _refine_board(dets: dict[str, BoardDetection], board: Board, shape: tuple[int, int], n_dist: int,
                  options: IntrinsicsOptions):
    """The object-releasing calibration (board shape estimated too), or None where it does not apply."""
    total = len(board.corner_points())
    if not options.refine_board or len(dets) < max(options.min_refine_views, 3) or \
            any(len(d) != total or not np.array_equal(d.ids, np.arange(total)) for d in dets.values()):
        return None
    fixed = (board.cols - 1) if isinstance(board, CheckerBoard) else (board.squares_x - 2)
    obj = [d.object_points.astype(np.float32) for d in dets.values()]
    img = [d.image_points.astype(np.float32).reshape(-1, 1, 2) for d in dets.values()]
    h, w = shape
    try:
        out = cv2.calibrateCameraROExtended(obj, img, (w, h), int(fixed), None, None, flags=_flags(n_dist),
                                            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))
    except cv2.error as e:
        log.warning("the board's shape could not be estimated (%s); taking it as designed", e)
        return None
    rms, k, dist, rvecs, tvecs, points, std_i = out[:7]
    per_view = out[-1]
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not np.isfinite(points).all() or not np.isfinite(rms):
        return None
    return (float(rms), k, dist.ravel()[:n_dist], rvecs, tvecs, np.asarray(std_i).ravel(),
            np.asarray(per_view).ravel(), points)


def _outlier(names: list[str], per_view: np.ndarray, sharpness: dict[str, float],
             options: IntrinsicsOptions) -> tuple[int, str] | None:
    """The worst view if its residuals make it an outlier (see the module docstring), with the reason."""
    widths = np.array([sharpness.get(n, np.nan) for n in names])
    known = np.isfinite(widths)
    scale = np.ones(len(names))
    if known.any():
        scale[known] = np.sqrt(widths[known] / np.median(widths[known]))
    normalised = per_view / scale
    median = float(np.median(normalised))
    sigma = 1.4826 * float(np.median(np.abs(normalised - median)))
    worst = int(np.argmax(normalised))
    limit = max(options.outlier_factor * median, median + options.outlier_sigmas * sigma)
    if normalised[worst] <= limit or per_view[worst] <= options.outlier_min_px:
        return None
    blur = f" for its sharpness {widths[worst]:.1f} px" if known[worst] else ""
    return worst, (f"outlier: view RMS {per_view[worst]:.2f} px{blur} is {normalised[worst] / median:.1f}x the "
                   f"views' median {median:.2f} px and {(normalised[worst] - median) / max(sigma, 1e-9):.0f} "
                   f"robust sigmas above it")


def _residuals(dets: dict[str, BoardDetection], camera: CameraModel, rvecs, tvecs) -> tuple[np.ndarray, np.ndarray]:
    """Detected corners (N, 2) and their residuals, detected minus projected (N, 2), over all views."""
    points, residuals = [], []
    for det, rv, tv in zip(dets.values(), rvecs, tvecs):
        proj, _ = cv2.projectPoints(det.object_points.astype(np.float64), rv, tv, camera.K, camera.dist)
        points.append(det.image_points)
        residuals.append(det.image_points - proj.reshape(-1, 2))
    return np.concatenate(points), np.concatenate(residuals)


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
    sharpness: dict[str, float] = {}
    usable, rejected, board = detect_views(images, board, options=options, sharpness=sharpness)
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
        found = _outlier(list(usable), per_view, sharpness, options)
        if found is None or len(usable) <= min_views:
            break
        name = list(usable)[found[0]]
        rejected[name] = found[1]
        del usable[name]
    for name, reason in rejected.items():
        log.warning("calibration left out %s: %s", name, reason)
    board_points = None
    refined = _refine_board(usable, board, shape, options.dist_coefficients, options)
    if refined is not None:
        rms, k, dist, rvecs, tvecs, std_i, per_view, board_points = refined
        usable = {n: replace(d, object_points=board_points[d.ids]) for n, d in usable.items()}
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
    field_ = residual_field(*_residuals(usable, camera, rvecs, tvecs), shape)
    return IntrinsicsResult(camera, {n: float(e) for n, e in zip(names, per_view)}, std, rejected, cov, hint,
                            dict(usable), poses, board, {n: sharpness[n] for n in names if n in sharpness}, field_,
                            board_points)
