"""OpenCV's StereoSGBM as a matcher: the baseline users reach for, and the benchmarks' reference.

Defaults are the tuned values of ``benchmarks/stereo.py --tune`` (a grid search on the tuning
data, reported in ``benchmarks/README.md``); ``P1``/``P2`` follow OpenCV's recommendation
(8 and 32 x channels x block size squared) scaled by ``p_scale``. Unmatched pixels (OpenCV's
``minDisparity - 1``) are NaN; there is no per-pixel confidence, so matched pixels get 1.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from calibration.errors import ScannerError
from scanner.stereo.disparity import DisparityMap, check_range

MODES = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "hh": cv2.STEREO_SGBM_MODE_HH,
         "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY, "hh4": cv2.STEREO_SGBM_MODE_HH4}


@dataclass(frozen=True)
class SGBMOptions:
    """StereoSGBM's parameters (OpenCV names in brackets).

    Attributes
    ----------
    block_size : int
        Odd matching block size [blockSize].
    p_scale : float
        P1 = 8 p_scale channels block_size^2, P2 = 32 p_scale channels block_size^2 [P1, P2].
    mode : {"sgbm", "hh", "3way", "hh4"}
        Five directions, full eight (Hirschmüller), the 3-way variant, or four [mode].
    uniqueness : int
        Percentage margin of the best over the runner-up [uniquenessRatio].
    speckle_window, speckle_range : int
        Speckle filter: largest region size, and disparity variation within it [speckleWindowSize,
        speckleRange]; 0 disables.
    disp12_max_diff : int
        Left-right check tolerance in pixels, negative to disable [disp12MaxDiff].
    pre_filter_cap : int
        Clipping of the x-derivative prefilter [preFilterCap].
    colour : bool
        Match the colour images (channels = 3) instead of grey.
    pad : bool
        Pad both images on the left by the disparity range (edge replicated) and crop the result:
        StereoSGBM leaves the leftmost ``min_disp + levels`` columns unmatched otherwise.
    """

    block_size: int = 3
    p_scale: float = 2.0
    mode: str = "hh"
    uniqueness: int = 0
    speckle_window: int = 0
    speckle_range: int = 2
    disp12_max_diff: int = -1
    pre_filter_cap: int = 15
    colour: bool = False
    pad: bool = True

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.block_size % 2 == 0 or self.block_size < 1:
            raise ValueError(f"block_size must be odd and positive, got {self.block_size}")


def _prepare(image: np.ndarray, colour: bool) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8:
        hi = float(img.max()) if img.size else 1.0
        img = np.clip(img.astype(np.float32) * (255.0 / max(hi, 1e-6) if hi > 255 else 1.0), 0, 255).astype(np.uint8)
    if img.ndim == 3 and not colour:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(img)


def match(left: np.ndarray, right: np.ndarray, *, min_disp: int = 0, max_disp: int = 64,
          options: SGBMOptions = SGBMOptions()) -> DisparityMap:
    """StereoSGBM on a rectified pair; the range is widened to a multiple of 16 levels as OpenCV needs
    (disparities outside ``[min_disp, max_disp)`` are then unknown)."""
    a, b = _prepare(left, options.colour), _prepare(right, options.colour)
    if a.shape != b.shape:
        raise ScannerError(f"the left image is {a.shape[1]}x{a.shape[0]} but the right one {b.shape[1]}x{b.shape[0]}; "
                           f"a rectified pair has one size")
    min_disp, max_disp = check_range(min_disp, max_disp, a.shape[1])
    levels = -(-(max_disp - min_disp) // 16) * 16
    channels = a.shape[2] if a.ndim == 3 else 1
    area = options.block_size ** 2
    sgbm = cv2.StereoSGBM_create(
        minDisparity=min_disp, numDisparities=levels, blockSize=options.block_size,
        P1=round(8 * options.p_scale * channels * area), P2=round(32 * options.p_scale * channels * area),
        disp12MaxDiff=options.disp12_max_diff, preFilterCap=options.pre_filter_cap,
        uniquenessRatio=options.uniqueness, speckleWindowSize=options.speckle_window,
        speckleRange=options.speckle_range, mode=MODES[options.mode])
    t = time.perf_counter()
    border = max(0, min_disp + levels) if options.pad else 0
    if border:
        pad = ((0, 0), (border, 0)) + ((0, 0),) * (a.ndim - 2)
        raw = sgbm.compute(np.pad(a, pad, mode="edge"), np.pad(b, pad, mode="edge"))[:, border:]
    else:
        raw = sgbm.compute(a, b)
    elapsed = time.perf_counter() - t
    disp = raw.astype(np.float32) / 16.0
    disp[(raw < min_disp * 16) | (disp >= max_disp)] = np.nan
    conf = np.where(np.isfinite(disp), 1.0, 0.0).astype(np.float32)
    return DisparityMap(disp, conf, min_disp, max_disp, None, {"sgbm": elapsed})
