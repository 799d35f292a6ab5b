"""The working volume of a turntable rig and the removal of everything outside it.

Why numba in :meth:`WorkingVolume.crop`: moving a view's points to the
turntable frame, testing them and copying the kept ones into a new scan took
eight full-image array passes (about 50 ms of CPU a 1280x1024 view); one
compiled pass (``cache=True``) does it, with the float64 transform of
:func:`calibration.frames.apply` operation for operation, so the kept pixels are
the same (``tests/scanner/test_kernels_reference.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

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
        h, w = scan.valid.shape
        points = np.empty((h, w, 3), np.float32)
        normals = np.empty((h, w, 3), np.float32)
        confidence = np.empty((h, w), np.float32)
        valid = np.empty((h, w), bool)
        _crop(np.ascontiguousarray(scan.points, np.float32), scan.valid, scan.confidence,
              np.ascontiguousarray(scan.normals, np.float32), np.asarray(scan.turntable_from_camera, float),
              self.radius_m**2, self.platform_margin_m, self.height_m, points, valid, confidence, normals)
        return RangeScan(points, valid, confidence, normals, scan.camera, scan.turntable_from_camera.copy(),
                         scan.angle_deg)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _crop(points, valid, confidence, normals, t, radius2, z_min, z_max, out_points, out_valid, out_conf,
          out_normals):
    """``RangeScan.masked`` of the valid pixels whose point, moved by ``t``, is inside the volume."""
    h, w = valid.shape
    for y in range(h):
        for x in range(w):
            keep = False
            if valid[y, x]:
                px, py, pz = np.float64(points[y, x, 0]), np.float64(points[y, x, 1]), np.float64(points[y, x, 2])
                wx = px * t[0, 0] + py * t[0, 1] + pz * t[0, 2] + t[0, 3]
                wy = px * t[1, 0] + py * t[1, 1] + pz * t[1, 2] + t[1, 3]
                wz = px * t[2, 0] + py * t[2, 1] + pz * t[2, 2] + t[2, 3]
                keep = wx * wx + wy * wy <= radius2 and wz >= z_min and wz <= z_max
            out_valid[y, x] = keep
            out_conf[y, x] = np.float32(confidence[y, x]) if keep else np.float32(0.0)
            for k in range(3):
                out_points[y, x, k] = points[y, x, k] if keep else np.float32(np.nan)
                out_normals[y, x, k] = normals[y, x, k] if keep else np.float32(0.0)
