"""An OAK stereo camera as a range source: its on-device depth, or our matcher on its rectified mono pair.

``source="device"`` takes the depth that depthai's StereoDepth computed on the OAK
(:meth:`drivers.oak.depth.OakStereoDepth.capture_depth`) and makes a range scan in
the camera it is aligned to (:mod:`scanner.geometry.depth_scan`).
``source="matcher"`` takes the *rectified* mono pair the device matched
(:meth:`~drivers.oak.depth.OakStereoDepth.capture_rectified`, open the device with
``rectified=True``), matches it on the host with a matcher of :mod:`scanner.stereo`
(SGM by default) over the disparities of a depth range, and makes the range scan
through :mod:`scanner.geometry.disparity_scan`, in the rectified left camera's grid
(its pose includes the rectifying rotation). Filled (interpolated) disparities are
left out, as in every stereo range scan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from calibration.errors import ScannerError
from calibration.stereo import Rectification
from scanner.geometry.depth_scan import depth_to_range_scan
from scanner.geometry.disparity_scan import disparity_to_range_scan
from scanner.geometry.range_scan import RangeScan
from scanner.stereo import match
from scanner.stereo.disparity import check_range
from scanner.views.active_stereo import scan_options
from scanner.views.stereo_pair import scaled_rectification

SOURCES = ("device", "matcher")


@dataclass(frozen=True)
class OakStereoOptions:
    """How an OAK's frames become a range scan.

    Attributes
    ----------
    source : {"device", "matcher"}
        The OAK's own depth, or our matcher on its rectified pair.
    matcher : str
        A matcher of :mod:`scanner.stereo` (``source="matcher"``).
    matcher_options : dict
        Its options (defaults when empty).
    scale : float
        Match the rectified pair resized by this factor (0.5 halves a 1280x800 pair).
    min_depth_m, max_depth_m : float
        The depth range searched (it sets the disparity range, ``f B / z``) and kept.
    min_confidence : float
        Disparities with a lower matcher confidence are left out.
    """

    source: str = "device"
    matcher: str = "sgm"
    matcher_options: dict[str, Any] = field(default_factory=dict)
    scale: float = 1.0
    min_depth_m: float = 0.2
    max_depth_m: float = 2.0
    min_confidence: float = 0.05

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ScannerError(f"the OAK range source must be one of {', '.join(SOURCES)}, got {self.source!r}")
        if not 0 < self.min_depth_m < self.max_depth_m:
            raise ScannerError(f"need 0 < min_depth_m < max_depth_m, got {self.min_depth_m} and {self.max_depth_m}")
        if not 0.05 <= self.scale <= 2.0:
            raise ScannerError(f"the matching scale must be in 0.05..2, got {self.scale}")


def disparity_range(rectification: Rectification, min_depth_m: float, max_depth_m: float) -> tuple[int, int]:
    """``(min_disp, max_disp)`` (max exclusive) of the depths ``[min_depth_m, max_depth_m]``, within the image."""
    fb = rectification.focal_px * rectification.baseline_m
    width = rectification.size[0]
    lo = max(0, math.floor(fb / max_depth_m) - 1)
    hi = min(width, math.ceil(fb / min_depth_m) + 2)
    if hi - lo < 2:
        raise ScannerError(f"depths {min_depth_m}..{max_depth_m} m give no disparity inside a {width}-pixel image; "
                           f"widen the depth range")
    return check_range(lo, hi, width)


def rectified_pair_scan(left: np.ndarray, right: np.ndarray, rectification: Rectification, *,
                        options: OakStereoOptions = OakStereoOptions(source="matcher"),
                        turntable_from_camera: np.ndarray | None = None, angle_deg: float = 0.0) -> RangeScan:
    """A range scan from a pair rectified by ``rectification`` (an OAK's on-device one), matched here.

    ``turntable_from_camera``: the pose of the (unrectified) left camera, if known.
    """
    if left.shape[:2] != (rectification.size[1], rectification.size[0]):
        raise ScannerError(f"the rectified frames are {left.shape[1]}x{left.shape[0]} but the rectification is "
                           f"{rectification.size[0]}x{rectification.size[1]}")
    rect = scaled_rectification(rectification, options.scale)
    if options.scale != 1.0:
        size = rect.size
        left, right = (cv2.resize(im, size, interpolation=cv2.INTER_AREA) for im in (left, right))
    lo, hi = disparity_range(rect, options.min_depth_m, options.max_depth_m)
    values = {**scan_options(options.matcher), **options.matcher_options}
    disparity = match(left, right, method=options.matcher, min_disp=lo, max_disp=hi, options=values)
    return disparity_to_range_scan(disparity, rect, min_confidence=options.min_confidence,
                                   min_depth_m=options.min_depth_m, max_depth_m=options.max_depth_m,
                                   turntable_from_camera=turntable_from_camera, angle_deg=angle_deg)


def oak_range_scan(device, *, options: OakStereoOptions = OakStereoOptions(), timeout_s: float = 5.0,
                   turntable_from_camera: np.ndarray | None = None, angle_deg: float = 0.0) -> RangeScan:
    """One range scan from an open :class:`drivers.oak.depth.OakStereoDepth`, by ``options.source``.

    With ``source="device"`` the scan is in the camera the depth is aligned to (``device.model``);
    with ``"matcher"`` in the rectified left mono camera. ``turntable_from_camera`` is that camera's
    pose (the unrectified left mono camera's for ``"matcher"``).
    """
    if options.source == "device":
        frame = device.capture_depth(timeout_s=timeout_s)
        return depth_to_range_scan(frame.depth_m, frame.model, min_depth_m=options.min_depth_m,
                                   max_depth_m=options.max_depth_m, turntable_from_camera=turntable_from_camera,
                                   angle_deg=angle_deg)
    pair = device.capture_rectified(timeout_s=timeout_s)
    return rectified_pair_scan(pair.left, pair.right, pair.rectification, options=options,
                               turntable_from_camera=turntable_from_camera, angle_deg=angle_deg)
