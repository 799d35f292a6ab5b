"""Disparity maps of rectified pairs, and the checks every matcher runs on its input.

Conventions (Middlebury's): the left image is the reference; a left pixel at
column ``x`` with disparity ``d`` matches the right pixel at column ``x - d``
on the same row; disparities are searched over ``min_disp <= d < max_disp``
(``max_disp`` exclusive, as OpenCV's ``numDisparities`` counts levels).
Unknown disparities are NaN (written as ``inf`` to PFM files).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibration.errors import ScannerError

#: Largest disparity range a matcher accepts (levels); beyond it the cost volume does not fit in memory.
MAX_LEVELS = 1024


@dataclass(eq=False)
class DisparityMap:
    """The result of matching a rectified pair.

    Attributes
    ----------
    disparity : (H, W) float32
        Left-image disparity in pixels; NaN where unknown.
    confidence : (H, W) float32
        In [0, 1]; 0 where unknown. Matchers without a confidence measure give 1 where matched.
    min_disp, max_disp : int
        The searched range (``max_disp`` exclusive).
    filled : (H, W) bool
        Pixels whose disparity was interpolated from neighbours (occlusions and mismatches), not
        matched; they have a disparity but low confidence, and range scans leave them out.
    timings_s : dict
        Seconds per stage of the matcher.
    occluded : (H, W) bool or None
        Of the filled pixels, those the left-right check classed as occluded (seen in the left
        view only), filled from the background; None when the matcher does not tell.
    """

    disparity: np.ndarray
    confidence: np.ndarray
    min_disp: int
    max_disp: int
    filled: np.ndarray | None = None
    timings_s: dict[str, float] = field(default_factory=dict)
    occluded: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.disparity = np.asarray(self.disparity, dtype=np.float32)
        self.confidence = np.asarray(self.confidence, dtype=np.float32)
        if self.filled is None:
            self.filled = np.zeros(self.disparity.shape, bool)
        if self.confidence.shape != self.disparity.shape or self.filled.shape != self.disparity.shape:
            raise ValueError("disparity, confidence and filled must have one shape")

    @property
    def shape(self) -> tuple[int, int]:
        return self.disparity.shape

    @property
    def valid(self) -> np.ndarray:
        """Pixels with a disparity (matched or filled)."""
        return np.isfinite(self.disparity)

    @property
    def matched(self) -> np.ndarray:
        """Pixels with a matched (not interpolated) disparity."""
        return self.valid & ~self.filled

    @property
    def share_matched(self) -> float:
        return float(self.matched.mean())

    @property
    def share_valid(self) -> float:
        return float(self.valid.mean())

    def matched_only(self) -> DisparityMap:
        """The same map without the interpolated pixels."""
        keep = self.matched
        return DisparityMap(np.where(keep, self.disparity, np.nan), np.where(keep, self.confidence, 0.0),
                            self.min_disp, self.max_disp, None, dict(self.timings_s))


def check_range(min_disp: int, max_disp: int, width: int) -> tuple[int, int]:
    """``(min_disp, max_disp)`` as ints, or a :class:`ScannerError` naming the valid range."""
    if int(min_disp) != min_disp or int(max_disp) != max_disp:
        raise ScannerError(f"disparities must be whole numbers, got --min-disp {min_disp} --max-disp {max_disp}")
    lo, hi = int(min_disp), int(max_disp)
    if hi - lo < 2:
        raise ScannerError(f"--max-disp {hi} must exceed --min-disp {lo} by at least 2 (it is exclusive)")
    if hi - lo > MAX_LEVELS:
        raise ScannerError(f"a disparity range of {hi - lo} levels is too large (at most {MAX_LEVELS}); "
                           f"raise --min-disp or match a smaller (downscaled) pair")
    if hi > width or lo < -width + 2:
        raise ScannerError(f"--max-disp {hi} (or --min-disp {lo}) is out of range for an image {width} pixels "
                           f"wide: disparities must lie within (-{width - 2}, {width}]")
    return lo, hi


def as_grey_float(image: np.ndarray, what: str) -> np.ndarray:
    """An (H, W) float32 image from grey or RGB(A) uint8/uint16/float input."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = img[..., :3].astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
    elif img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    if img.ndim != 2:
        raise ScannerError(f"the {what} image has shape {img.shape}; give a grey (H, W) or colour (H, W, 3) image")
    return np.ascontiguousarray(img, dtype=np.float32)


def check_pair(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grey float32 versions of a rectified pair, or a :class:`ScannerError` if the sizes differ."""
    a, b = as_grey_float(left, "left"), as_grey_float(right, "right")
    if a.shape != b.shape:
        raise ScannerError(f"the left image is {a.shape[1]}x{a.shape[0]} but the right one {b.shape[1]}x{b.shape[0]}; "
                           f"a rectified pair has one size (rectify both with the same calibration)")
    if min(a.shape) < 8:
        raise ScannerError(f"the images are {a.shape[1]}x{a.shape[0]}: too small to match (at least 8x8)")
    return a, b
