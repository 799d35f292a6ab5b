"""Finding calibration boards in photographs (the detectors behind :meth:`Board.detect`).

All the detection is OpenCV's; this module only chains its detectors so that real photographs
under room light are found: ``findChessboardCornersSB`` (exhaustive search, accurate corners)
first, then the classic ``findChessboardCorners`` with ``cornerSubPix``, each on the image and on
a CLAHE-equalised copy. ChArUco boards go through ``aruco.ArucoDetector`` (markers, found once) and
``aruco.CharucoDetector`` (corners from those markers) in both the current and the legacy
(OpenCV < 4.6) layout, keeping whichever finds more corners.
"""

from __future__ import annotations

import logging
from typing import Protocol

import cv2
import numpy as np

#: Fewest ChArUco corners a detection must have (and they must not be collinear).
MIN_CHARUCO_CORNERS = 6


class CharucoBoard(Protocol):
    """What the ChArUco detector needs of a board (:class:`calibration.boards.CharucoBoard` has it).

    A protocol rather than an import keeps the arrow one way: ``boards`` uses the detectors,
    the detectors do not import ``boards``.
    """

    squares_x: int
    squares_y: int
    legacy: bool | None

    def cv_board(self, *, legacy: bool | None = None) -> cv2.aruco.CharucoBoard: ...

    def corner_points(self) -> np.ndarray: ...


log = logging.getLogger(__name__)

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)


def _clahe(grey: np.ndarray) -> np.ndarray:
    return cv2.createCLAHE(clipLimit=3.0, tileGridSize=(8, 8)).apply(grey)


def _orient(grey: np.ndarray, corners: np.ndarray, pattern_size: tuple[int, int]) -> np.ndarray:
    """Order detected corners as the board frame's ids (row-major, corner 0 next to the black top-left square).

    The detectors may start at any end of the grid and run either way. First the order is made
    right-handed (x along a row, y down the columns, seen from the printed face); then of the
    two remaining orders (a half turn apart) the one whose square between corners 0 and
    ``cols + 1`` is black wins. A board whose inner-corner counts add to an even number looks
    the same turned half way, so there corner 0 is put nearest the image's top-left, which
    makes two cameras seeing the board the same way up agree on the ids. (A square board,
    cols == rows, is also ambiguous under quarter turns; that is not resolved.)
    """
    cols, rows = pattern_size
    g = corners.reshape(rows, cols, 2)
    ex, ey = g[0, -1] - g[0, 0], g[-1, 0] - g[0, 0]
    if ex[0] * ey[1] - ex[1] * ey[0] < 0:
        g = g[:, ::-1]
    if (cols + rows) % 2 == 1:
        def level(r: int, c: int) -> float:
            centre = g[r : r + 2, c : c + 2].reshape(-1, 2).mean(axis=0).astype(np.float32)
            return float(cv2.getRectSubPix(grey, (3, 3), (float(centre[0]), float(centre[1]))).mean())
        rotate = level(0, 0) > level(0, 1)     # square (1, 1) of the board is black, (1, 2) white
    else:
        rotate = g[0, 0].sum() > g[-1, -1].sum()
    if rotate:
        g = g[::-1, ::-1]
    return np.ascontiguousarray(g.reshape(-1, 2))


def _spacing(corners: np.ndarray, pattern_size: tuple[int, int]) -> float:
    grid = corners.reshape(-1, pattern_size[0], 2)
    return float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=2)))


def _subpix_window(corners: np.ndarray, pattern_size: tuple[int, int]) -> int:
    return int(np.clip(_spacing(corners, pattern_size) * 0.3, 2, 11))


def refine_checkerboard(grey: np.ndarray, corners: np.ndarray, pattern_size: tuple[int, int], *,
                        min_window_px: float) -> np.ndarray:
    """Corners refined again with a half-window of at least ``min_window_px`` (a blurred view's edges
    are wider than the default window), at most 0.45 of the corner spacing; (N, 2) float64."""
    default = _subpix_window(corners, pattern_size)
    win = int(min(np.ceil(min_window_px), max(default, int(0.45 * _spacing(corners, pattern_size)))))
    if win <= default:
        return corners
    out = cv2.cornerSubPix(grey, corners.reshape(-1, 1, 2).astype(np.float32), (win, win), (-1, -1),
                           _SUBPIX_CRITERIA)
    return out.reshape(-1, 2).astype(np.float64)


def detect_checkerboard(grey: np.ndarray, pattern_size: tuple[int, int]) -> np.ndarray | None:
    """(N, 2) float64 sub-pixel inner corners of a checkerboard in row-major order, or None."""
    # CALIB_CB_ACCURACY is left out: on the real webcam views of tests/calibration its corners
    # gave an RMS of 0.20 px against 0.14 px for cornerSubPix, which refines every detection here.
    sb_flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_NORMALIZE_IMAGE
    classic_flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    detectors = (("findChessboardCornersSB", lambda im: cv2.findChessboardCornersSB(im, pattern_size, flags=sb_flags)),
                 ("findChessboardCorners", lambda im: cv2.findChessboardCorners(im, pattern_size, flags=classic_flags)))
    for name, find in detectors:
        for equalised in (False, True):
            found, corners = find(_clahe(grey) if equalised else grey)
            if not found:
                continue
            log.debug("checkerboard found by %s%s", name, " (CLAHE)" if equalised else "")
            corners = corners.reshape(-1, 1, 2).astype(np.float32)
            win = _subpix_window(corners.reshape(-1, 2), pattern_size)
            corners = cv2.cornerSubPix(grey, corners, (win, win), (-1, -1), _SUBPIX_CRITERIA)
            return _orient(grey, corners.reshape(-1, 2).astype(np.float64), pattern_size)
    return None


def _aruco_parameters():
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return params


def _markers(grey: np.ndarray, board: CharucoBoard) -> tuple[tuple, np.ndarray | None]:
    """ArUco markers of the board's dictionary: on the image, or its CLAHE copy when that finds more.

    Found once and shared by both layouts' corner interpolation (the marker search is the
    expensive part of ChArUco detection).
    """
    detector = cv2.aruco.ArucoDetector(board.cv_board().getDictionary(), _aruco_parameters())
    corners, ids, _ = detector.detectMarkers(grey)
    expected = board.squares_x * board.squares_y // 2
    if ids is None or len(ids) < max(2, expected // 4):
        c2, i2, _ = detector.detectMarkers(_clahe(grey))
        if i2 is not None and (ids is None or len(i2) > len(ids)):
            corners, ids = c2, i2
    return corners, ids


def _charuco_corners(grey: np.ndarray, board: CharucoBoard, legacy: bool,
                     markers: tuple[tuple, np.ndarray | None]) -> tuple[np.ndarray, np.ndarray] | None:
    """ChArUco corners interpolated from the markers in one layout, refined on ``grey``."""
    marker_corners, marker_ids = markers
    if marker_ids is None or len(marker_ids) == 0:
        return None
    detector = cv2.aruco.CharucoDetector(board.cv_board(legacy=legacy), cv2.aruco.CharucoParameters(),
                                         _aruco_parameters())
    corners, ids, _, _ = detector.detectBoard(grey, None, None, marker_corners, marker_ids)
    if ids is None or len(ids) == 0:
        return None
    return np.asarray(ids).ravel().astype(int), np.asarray(corners, dtype=np.float64).reshape(-1, 2)


def detect_charuco(grey: np.ndarray, board: CharucoBoard) -> tuple[np.ndarray, np.ndarray, bool | None] | None:
    """``(ids, (N, 2) corners, layout)`` of a ChArUco board (>= 6 corners, not collinear), or None.

    Both layouts are tried unless ``board.legacy`` says which. On a partial view the wrong
    layout can fit as well as the right one, with every id off by a square; then ``layout`` is
    None (the current layout's corners are returned) and callers settle the layout over many
    views. Otherwise ``layout`` is True for the legacy layout, False for the current one.
    """
    total = len(board.corner_points())
    markers = _markers(grey, board)
    results: dict[bool, tuple[np.ndarray, np.ndarray]] = {}
    for legacy in (False, True) if board.legacy is None else (board.legacy,):
        found = _charuco_corners(grey, board, legacy, markers)
        if found is not None:
            results[legacy] = found
            if found[0].size == total:   # every corner: the other layout cannot fit as well
                break
    if not results:
        return None
    legacy = max(results, key=lambda k: (results[k][0].size, not k))
    ids, corners = results[legacy]
    layout: bool | None = legacy
    if board.legacy is None and len(results) == 2 and results[True][0].size == results[False][0].size:
        layout = None
    if ids.size < MIN_CHARUCO_CORNERS:
        return None
    if board.cv_board(legacy=legacy).checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
        return None
    order = np.argsort(ids)
    return ids[order], corners[order], layout
