"""Is a pair rectified? Corresponding points of a rectified pair lie on the same row.

ORB features are matched between the two images (cross-checked, Lowe's ratio test) and the
vertical offsets of the matches measured; their median must stay within a pixel or so. A
pair straight from two cameras (toed in, rotated, distorted) shows offsets of several to
tens of pixels.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from calibration.errors import ScannerError

log = logging.getLogger(__name__)

#: Largest median vertical offset (pixels) accepted as rectified.
MAX_VERTICAL_PX = 1.0
_MIN_MATCHES = 12


@dataclass(frozen=True)
class VerticalDisparity:
    """Vertical offsets ``y_right - y_left`` of matched features."""

    median_abs_px: float
    p90_abs_px: float
    matches: int


def _u8(image: np.ndarray) -> np.ndarray:
    a = np.asarray(image, dtype=np.float32)
    if a.ndim == 3:
        a = a[..., :3] @ np.array([0.299, 0.587, 0.114], np.float32)
    hi = float(a.max()) if a.size else 1.0
    if hi > 255:
        a = a * (255.0 / hi)
    return np.clip(a, 0, 255).astype(np.uint8)


def vertical_disparity(left: np.ndarray, right: np.ndarray, *, features: int = 1500) -> VerticalDisparity | None:
    """The vertical offsets of matched ORB features, or None when fewer than a dozen match."""
    orb = cv2.ORB_create(nfeatures=features)
    a, b = _u8(left), _u8(right)
    ka, da = orb.detectAndCompute(a, None)
    kb, db = orb.detectAndCompute(b, None)
    if da is None or db is None or len(ka) < _MIN_MATCHES or len(kb) < _MIN_MATCHES:
        return None
    pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(da, db, k=2)
    good = [m for m, n in (p for p in pairs if len(p) == 2) if m.distance < 0.75 * n.distance]
    if len(good) < _MIN_MATCHES:
        return None
    dy = np.array([kb[m.trainIdx].pt[1] - ka[m.queryIdx].pt[1] for m in good])
    dx = np.array([ka[m.queryIdx].pt[0] - kb[m.trainIdx].pt[0] for m in good])
    # Keep the consistent majority: matches far from the median offset are wrong matches.
    med_y, med_x = np.median(dy), np.median(dx)
    spread = max(3.0, 3.0 * float(np.median(np.abs(dy - med_y))) * 1.4826)
    keep = np.abs(dy - med_y) <= max(spread, 0.1 * a.shape[0])
    keep &= np.abs(dx - med_x) <= 0.5 * a.shape[1]
    if keep.sum() < _MIN_MATCHES:
        return None
    ady = np.abs(dy[keep])
    return VerticalDisparity(float(np.median(ady)), float(np.percentile(ady, 90)), int(keep.sum()))


def check_rectified(left: np.ndarray, right: np.ndarray, *, max_px: float = MAX_VERTICAL_PX) -> VerticalDisparity | None:
    """Raise a :class:`ScannerError` naming the measured vertical disparity when the pair is not rectified."""
    v = vertical_disparity(left, right)
    if v is None:
        log.info("too few features match to check that the pair is rectified; assuming it is")
        return None
    if v.median_abs_px > max_px:
        raise ScannerError(f"the pair is not rectified: matching features lie {v.median_abs_px:.1f} px apart "
                           f"vertically (median of {v.matches}; 90% within {v.p90_abs_px:.1f} px; at most "
                           f"{max_px:g} px expected); rectify it first: give --calibration RIG.json with the "
                           f"stereo calibration ('scanner calibrate stereo')")
    return v
