"""One active-stereo view: a pair of frames under a projected speckle texture to a posed range scan.

The projector only adds texture (it needs no calibration); depth comes from the two
calibrated cameras. The raw pair is rectified, matched by SGM in two passes (a quarter-scale
pass over the disparities of the whole working volume finds the range the object actually
spans; the full pass then searches only that, with a margin), and the disparities become a
range scan in the rectified left camera's grid, posed from the turntable angle.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.working_volume import WorkingVolume
from scanner.stereo import match
from scanner.stereo.disparity import DisparityMap
from scanner.views.stereo_pair import stereo_geometry


@dataclass(frozen=True)
class ActiveStereoOptions:
    """How an active-stereo view is matched.

    Attributes
    ----------
    matcher : str
        A matcher of :mod:`scanner.stereo` (default ``sgm``).
    scale : float
        Match the rectified pair resized by this factor (memory and time grow with its square
        times the disparity range).
    min_confidence : float
        Disparities with a lower matcher confidence are left out of the range scan.
    coarse_margin_px : int
        Margin around the coarse pass's disparity range (matching-scale pixels).
    """

    matcher: str = "sgm"
    scale: float = 0.75
    min_confidence: float = 0.05
    coarse_margin_px: int = 10


@dataclass(eq=False)
class StereoViewProducts:
    scan: RangeScan
    disparity: DisparityMap
    timings_s: dict[str, float]


def scan_options(matcher: str) -> dict:
    """Matcher options for range scans, which leave the filled pixels out: SGM skips re-estimating them
    (its plane refinement and weighted median; the scans are the same, in less time)."""
    return {"wm_radius": 0, "planes": False} if matcher == "sgm" else {}


def search_range(left: np.ndarray, right: np.ndarray, lo: int, hi: int, *, margin_px: int) -> tuple[int, int]:
    """The disparity range the scene spans, from an SGM pass at a quarter of the size over ``[lo, hi)``."""
    h, w = left.shape[:2]
    size = (max(16, w // 4), max(16, h // 4))
    small = [cv2.resize(x, size, interpolation=cv2.INTER_AREA) for x in (left, right)]
    coarse = match(small[0], small[1], method="sgm", min_disp=lo // 4 - 1, max_disp=-(-hi // 4) + 2,
                   options={"fill": False})
    sure = coarse.matched & (coarse.confidence > 0.1)
    if sure.sum() < 50:
        return lo, hi
    d = coarse.disparity[sure] * (w / size[0])
    a, b = np.percentile(d, [0.2, 99.8])
    return max(lo, int(np.floor(a)) - margin_px), min(hi, int(np.ceil(b)) + margin_px + 1)


def process_active_stereo_view(left: np.ndarray, right: np.ndarray, calibration: RigCalibration, angle_deg: float, *,
                               volume: WorkingVolume, options: ActiveStereoOptions = ActiveStereoOptions()
                               ) -> StereoViewProducts:
    """Rectify, match and triangulate one view's speckle pair (raw frames of the left and right camera)."""
    if left.shape[:2] != calibration.camera.shape:
        raise ScannerError(f"frames are {left.shape[1]}x{left.shape[0]} but the calibrated camera is "
                           f"{calibration.camera.width}x{calibration.camera.height}")
    t0 = time.perf_counter()
    geometry = stereo_geometry(calibration, scale=options.scale)
    a, b = geometry.rectify(left, right)
    lo, hi = geometry.disparity_range(volume, calibration.camera_from_base)
    t1 = time.perf_counter()
    lo, hi = search_range(a, b, lo, hi, margin_px=options.coarse_margin_px)
    t2 = time.perf_counter()
    disparity = match(a, b, method=options.matcher, min_disp=lo, max_disp=hi, options=scan_options(options.matcher))
    t3 = time.perf_counter()
    scan = geometry.range_scan(disparity, calibration, angle_deg, volume=volume, min_confidence=options.min_confidence)
    t4 = time.perf_counter()
    return StereoViewProducts(scan, disparity, {"rectify": t1 - t0, "coarse": t2 - t1, "match": t3 - t2,
                                                "triangulate": t4 - t3})
