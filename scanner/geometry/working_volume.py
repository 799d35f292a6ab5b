"""The working volume of a turntable rig and the removal of everything outside it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration import frames
from scanner.geometry.range_scan import RangeScan


@dataclass(frozen=True)
class WorkingVolume:
    """A vertical cylinder on the platform, in the turntable frame.

    Attributes
    ----------
    radius_m, height_m : float
        Size of the cylinder standing on the platform around the axis.
    platform_margin_m : float
        Points lower than this above the platform surface are the platform.
    """

    radius_m: float = 0.12
    height_m: float = 0.26
    platform_margin_m: float = 0.0015

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Mask of turntable-frame points (..., 3) inside the volume and above the platform."""
        r2 = points[..., 0] ** 2 + points[..., 1] ** 2
        z = points[..., 2]
        return (r2 <= self.radius_m**2) & (z >= self.platform_margin_m) & (z <= self.height_m)

    def crop(self, scan: RangeScan) -> RangeScan:
        """Keep the points of ``scan`` (posed in the turntable frame) that lie inside the volume."""
        # Only valid points can be kept, so only they are moved (float64, as the rest of the pipeline).
        keep = np.zeros(scan.valid.shape, bool)
        keep[scan.valid] = self.contains(frames.apply(scan.turntable_from_camera,
                                                      scan.points[scan.valid].astype(np.float64)))
        return scan.masked(keep)
