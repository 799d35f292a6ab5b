"""Finding calibration boards in photographs (the detectors behind :meth:`Board.detect`).

All the detection is OpenCV's; this module only chains its detectors so that real photographs
under room light are found: ``findChessboardCornersSB`` (exhaustive search, accurate corners)
first, then the classic ``findChessboardCorners`` with ``cornerSubPix``, each on the image and on
a CLAHE-equalised copy. ChArUco boards go through ``aruco.CharucoDetector`` in both the current
and the legacy (OpenCV < 4.6) layout, keeping whichever finds more corners.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from calibration.boards import CharucoBoard

log = logging.getLogger(__name__)

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)


def _clahe(grey: np.ndarray) -> np.ndarray:
    return cv2.createCLAHE(clipLimit=3.0, tileGridSize=(8, 8)).apply(grey)


def _orient(corners: np.ndarray, pattern_size: tuple[int, int]) -> np.ndarray:
    """Put corner 0 nearest the image's top-left when the board looks the same turned 180 degrees.

    A checkerboard whose inner-corner counts add to an even number is symmetric under a half
    turn, so the detector's start corner is arbitrary; this rule makes two cameras that see the
    board the same way up agree on the ids.
    """
    cols, rows = pattern_size
    if (cols + rows) % 2 == 0 and corners[0].sum() > corners[-1].sum():
        return corners[::-1].copy()
    return corners


def _subpix_window(corners: np.ndarray, pattern_size: tuple[int, int]) -> int:
    cols = pattern_size[0]
    grid = corners.reshape(-1, cols, 2)
    spacing = float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=2)))
    return int(np.clip(spacing * 0.3, 2, 11))


def detect_checkerboard(grey: np.ndarray, pattern_size: tuple[int, int]) -> np.ndarray | None:
    """(N, 2) float64 sub-pixel inner corners of a checkerboard in row-major order, or None."""
    sb_flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE
    classic_flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    candidates = (grey, None)  # None: the CLAHE copy, made only when needed
    for attempt in range(2):
        img = candidates[attempt] if attempt == 0 else _clahe(grey)
        found, corners = cv2.findChessboardCornersSB(img, pattern_size, flags=sb_flags)
        if found:
            log.debug("checkerboard found by findChessboardCornersSB%s", " (CLAHE)" if attempt else "")
            return _orient(corners.reshape(-1, 2).astype(np.float64), pattern_size)
    for attempt in range(2):
        img = grey if attempt == 0 else _clahe(grey)
        found, corners = cv2.findChessboardCorners(img, pattern_size, flags=classic_flags)
        if found:
            win = _subpix_window(corners.reshape(-1, 2), pattern_size)
            corners = cv2.cornerSubPix(grey, corners.astype(np.float32), (win, win), (-1, -1), _SUBPIX_CRITERIA)
            log.debug("checkerboard found by findChessboardCorners%s", " (CLAHE)" if attempt else "")
            return _orient(corners.reshape(-1, 2).astype(np.float64), pattern_size)
    return None


def _charuco_once(grey: np.ndarray, board: CharucoBoard, legacy: bool) -> tuple[np.ndarray, np.ndarray] | None:
    cv_board = board.cv_board(legacy=legacy)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.CharucoDetector(cv_board, cv2.aruco.CharucoParameters(), params)
    corners, ids, _, _ = detector.detectBoard(grey)
    if ids is None or len(ids) == 0:
        return None
    return np.asarray(ids).ravel().astype(int), np.asarray(corners, dtype=np.float64).reshape(-1, 2)


def detect_charuco(grey: np.ndarray, board: CharucoBoard) -> tuple[np.ndarray, np.ndarray] | None:
    """``(ids, (N, 2) corners)`` of a ChArUco board (>= 6 corners, not collinear), or None."""
    from calibration.boards import MIN_CHARUCO_CORNERS

    best = None
    for legacy in (False, True):
        for img in (grey, _clahe(grey)) if legacy is False else (grey,):
            found = _charuco_once(img, board, legacy)
            if found is not None and (best is None or found[0].size > best[1][0].size):
                best = (legacy, found)
            if best is not None and best[1][0].size >= 0.5 * len(board.corner_points()):
                break
        if best is not None and best[1][0].size >= 0.5 * len(board.corner_points()):
            break
    if best is None:
        return None
    legacy, (ids, corners) = best
    if ids.size < MIN_CHARUCO_CORNERS:
        return None
    if board.cv_board(legacy=legacy).checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
        return None
    order = np.argsort(ids)
    return ids[order], corners[order]
