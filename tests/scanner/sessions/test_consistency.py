"""Figures of a reconstruction without ground truth: platform points of frames moved by registration's corrections."""

import numpy as np

from calibration import frames
from calibration.camera_model import CameraModel
from calibration.turntable_markers import corner_agreement
from scanner.geometry.range_scan import RangeScan
from scanner.sessions.consistency import moved_by_registration

CAMERA = CameraModel(8, 6, np.array([[10.0, 0, 3.5], [0, 10.0, 2.5], [0, 0, 1]]))


def _scan(angle_deg: float, pose: np.ndarray) -> RangeScan:
    shape = CAMERA.shape
    return RangeScan(np.zeros((*shape, 3), np.float32), np.zeros(shape, bool), np.zeros(shape, np.float32),
                     np.zeros((*shape, 3), np.float32), CAMERA, pose, angle_deg)


def test_each_frame_moves_with_the_range_scan_nearest_its_angle():
    # Four range scans a quarter turn apart; registration turned the one at 180 deg by 0.5 deg about the axis.
    poses = [frames.rotation_z(a) for a in (0.0, 90.0, 180.0, 270.0)]
    scans = [_scan(a, p) for a, p in zip((0.0, 90.0, 180.0, 270.0), poses)]
    registered = [s.with_pose(frames.rotation_z(0.5) @ s.turntable_from_camera if s.angle_deg == 180.0
                              else s.turntable_from_camera) for s in scans]
    corner = {7: np.array([[0.09, 0.0, 0.0], [0.0, 0.09, 0.0]])}     # the same marker corners in every frame
    angles = [10.0, 100.0, 170.0, 190.0, 280.0, 350.0]
    moved = moved_by_registration([corner] * len(angles), angles, scans, registered)
    turned = frames.apply(frames.rotation_z(0.5), corner[7])
    for angle, m in zip(angles, moved):
        expected = turned if 135.0 < angle < 225.0 else corner[7]
        np.testing.assert_allclose(m[7], expected, atol=1e-12)
    pairs = [(0, 3), (1, 4), (2, 5)]                                  # (10, 190), (100, 280), (170, 350)
    before = corner_agreement([corner] * len(angles), pairs)
    after = corner_agreement(moved, pairs)
    assert before["median_mm"] == 0.0
    # Two of the three pairs now differ by the 0.5 deg turn at 90 mm: 0.785 mm, all of it round the axis.
    assert after["pairs"] == 3 and abs(after["median_mm"] - 2 * 90 * np.sin(np.deg2rad(0.25))) < 1e-3
    assert after["radial_mad_mm"] < 1e-3 and after["vertical_mad_mm"] < 1e-9
