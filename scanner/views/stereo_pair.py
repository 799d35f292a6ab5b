"""What the stereo views share: the rectification of the calibrated pair, the disparity range
that covers the working volume, and a disparity map turned into a posed, cropped range scan.

The rectification comes from the rig calibration's camera and stereo pair only (never the
projector). It keeps every pixel of both views (``alpha = 1``): with toed-in cameras the
cropping rectification (``alpha = 0``) zooms in by about 1.9 on the simulated rig and cuts off
the bottom of the working volume, where objects stand. Matching may run on the rectified pair
resized by ``scale`` (a cost volume of a
full-resolution pair over the whole working volume does not fit in memory); the range scan
then has the scaled rectified camera's grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calibration import frames
from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from calibration.stereo import Rectification, rectify_pair
from scanner.geometry.disparity_scan import disparity_to_range_scan
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.turntable_pose import turntable_from_camera
from scanner.geometry.working_volume import WorkingVolume
from scanner.stereo.disparity import DisparityMap


@dataclass(eq=False)
class StereoGeometry:
    """A calibrated pair's rectification at the matching scale."""

    rectification: Rectification       # at full resolution
    scale: float
    matched: Rectification             # the same, for the images as matched (scaled)

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rectified pair at the matching scale."""
        a, b = self.rectification.remap(left, right)
        if self.scale == 1.0:
            return a, b
        w, h = self.matched.size
        return (cv2.resize(a, (w, h), interpolation=cv2.INTER_AREA),
                cv2.resize(b, (w, h), interpolation=cv2.INTER_AREA))

    def disparity_range(self, volume: WorkingVolume, camera_from_base: np.ndarray, *,
                        margin_px: int = 4) -> tuple[int, int]:
        """``(min_disp, max_disp)`` (matching scale) of every point of the working volume in view, at any
        turntable angle: the volume is a cylinder about the axis, so one angle covers all."""
        ang = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        zs = np.linspace(0.0, volume.height_m, 7)
        rs = np.linspace(0.0, volume.radius_m, 4)
        pts = np.array([[r * np.cos(a), r * np.sin(a), z] for a in ang for z in zs for r in rs])
        cam = frames.apply(camera_from_base, pts)
        rect = cam @ np.asarray(self.matched.R1, dtype=float).T
        p1, p2 = self.matched.P1, self.matched.P2
        z = rect[:, 2]
        ok = z > 1e-3
        xl = p1[0, 0] * rect[ok, 0] / z[ok] + p1[0, 2]
        xr = (p2[0, 0] * rect[ok, 0] + p2[0, 3]) / z[ok] + p2[0, 2]
        yl = p1[1, 1] * rect[ok, 1] / z[ok] + p1[1, 2]
        w, h = self.matched.size
        inside = (xl >= 0) & (xl < w) & (yl >= 0) & (yl < h)
        if not inside.any():
            raise ScannerError("the working volume is not in the left camera's view; check the calibration")
        d = (xl - xr)[inside]
        lo = int(np.floor(d.min())) - margin_px
        hi = int(np.ceil(d.max())) + margin_px + 1
        return lo, hi

    def range_scan(self, disparity: DisparityMap, calibration: RigCalibration, angle_deg: float, *,
                   volume: WorkingVolume, min_confidence: float = 0.0) -> RangeScan:
        """The disparity map as a range scan posed from the turntable angle, cropped to the volume."""
        pose = turntable_from_camera(calibration.camera_from_base, angle_deg)
        scan = disparity_to_range_scan(disparity, self.matched, min_confidence=min_confidence,
                                       turntable_from_camera=pose, angle_deg=angle_deg)
        return volume.crop(scan)


def scaled_rectification(rect: Rectification, scale: float) -> Rectification:
    """The rectification of the same pair with its images resized by ``scale`` (projections scaled; the
    remap tables are placeholders of the scaled size: scaled images are resized rectified ones)."""
    if scale == 1.0:
        return rect
    s = np.diag([scale, scale, 1.0])
    w, h = rect.size
    size = (max(8, round(w * scale)), max(8, round(h * scale)))
    lm = tuple(np.zeros((size[1], size[0]), np.float32) for _ in range(2))
    return Rectification(rect.R1, rect.R2, s @ rect.P1, s @ rect.P2, rect.Q, lm, lm, rect.vertical_disparity_rms_px,
                         rect.vertical_disparity_max_px)


_CACHE: dict[tuple[bytes, float], StereoGeometry] = {}


def stereo_geometry(calibration: RigCalibration, *, scale: float = 1.0) -> StereoGeometry:
    """The rectification of the calibration's stereo pair (cached per calibration and scale)."""
    if calibration.stereo is None:
        raise ScannerError("the rig calibration has no stereo pair; calibrate the two cameras "
                           "('scanner calibrate stereo', or the demo's calibration session with a stereo method)")
    if not 0.05 <= scale <= 2.0:
        raise ScannerError(f"the matching scale must be in 0.05..2, got {scale}")
    pair = calibration.stereo
    key = (b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in
                    (calibration.camera.K, calibration.camera.dist, pair.right.K, pair.right.dist,
                     pair.right_from_camera)) + bytes(str(calibration.camera.shape), "ascii"), float(scale))
    if key not in _CACHE:
        if len(_CACHE) > 8:
            _CACHE.clear()
        rect = rectify_pair(calibration.camera, pair, alpha=1.0)
        _CACHE[key] = StereoGeometry(rect, float(scale), scaled_rectification(rect, float(scale)))
    return _CACHE[key]
