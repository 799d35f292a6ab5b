"""Agreement between views where they see the same surface, on synthetic range scans with a known offset."""

import numpy as np

from calibration.camera_model import CameraModel
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.scan_agreement import (
    far_view_agreement,
    half_turn_agreement,
    pair_agreement,
    unsupported_area,
)

CAMERA = CameraModel(80, 60, np.array([[100.0, 0, 39.5], [0, 100.0, 29.5], [0, 0, 1]]))


def _plane_scan(depth_m: float, angle_deg: float, *, flip: bool = False) -> RangeScan:
    """A fronto-parallel plane at ``depth_m``, posed so that every scan sees it at the same place."""
    rays = CAMERA.pixel_rays().astype(np.float64)
    pts = (rays * depth_m).astype(np.float32)
    normals = np.zeros_like(pts)
    normals[..., 2] = 1.0 if flip else -1.0          # towards the camera (or the other face)
    valid = np.ones(CAMERA.shape, bool)
    return RangeScan(pts, valid, np.ones(CAMERA.shape, np.float32), normals, CAMERA, np.eye(4), angle_deg)


def _shifted(*, x: float = 0.0, z: float = 0.0) -> np.ndarray:
    pose = np.eye(4)
    pose[0, 3], pose[2, 3] = x, z
    return pose


def test_a_known_offset_is_measured_whatever_the_gate():
    a, b = _plane_scan(0.5, 0.0), _plane_scan(0.5004, 180.0)
    for gate in (0.001, 0.002, 0.005):
        agr = pair_agreement(a, b, gate_m=gate)
        assert agr.overlap_fraction > 0.99
        assert abs(agr.median_m - 0.0004) < 2e-5 and abs(agr.p90_m - 0.0004) < 2e-5


def test_an_offset_beyond_the_sample_spacing_is_measured_in_full():
    # 3 mm off, points 5 mm apart: a Euclidean 3 mm gate would see no overlap (or cut the distances off).
    a, b = _plane_scan(0.5, 0.0), _plane_scan(0.5, 180.0).with_pose(_shifted(z=0.003))
    for gate in (0.005, 0.01, 0.02):
        agr = pair_agreement(a, b, gate_m=gate)
        assert agr.overlap_fraction > 0.95 and abs(agr.median_m - 0.003) < 5e-5


def test_a_patch_beside_the_other_views_is_no_overlap():
    # Shifted sideways by 40 of its 80 columns (the points are 5 mm apart) and 1 mm along the normal.
    a, b = _plane_scan(0.5, 0.0), _plane_scan(0.5, 180.0).with_pose(_shifted(x=0.2, z=0.001))
    agr = pair_agreement(a, b, gate_m=0.02)
    assert abs(agr.overlap_fraction - 0.5) < 0.02 and abs(agr.median_m - 0.001) < 5e-5


def test_the_other_face_of_a_thin_part_is_not_taken_for_the_same_surface():
    a, back = _plane_scan(0.5, 0.0), _plane_scan(0.503, 180.0, flip=True)
    agr = pair_agreement(a, back, gate_m=0.005)
    assert agr.overlapping == 0 and np.isnan(agr.median_m)


def test_beyond_the_gate_there_is_no_overlap():
    agr = pair_agreement(_plane_scan(0.5, 0.0), _plane_scan(0.51, 180.0), gate_m=0.003)
    assert agr.overlapping == 0 and agr.points == 80 * 60


def test_half_turn_and_far_views_pick_their_pairs():
    scans = [_plane_scan(0.5 + 0.0001 * k, 90.0 * k) for k in range(4)]        # 0, 90, 180, 270 deg
    half = half_turn_agreement(scans, gate_m=0.002)
    assert half.pairs == 2                                                      # (0, 180) and (90, 270)
    assert abs(half.median_m - 0.0002) < 2e-5
    far = far_view_agreement(scans, min_separation_deg=90.0, gate_m=0.002)
    assert far.pairs == 6


def test_unsupported_area_is_the_surface_far_from_every_point():
    scan = _plane_scan(0.5, 0.0)
    pts = scan.points[scan.valid]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    z = float(pts[0, 2])
    # A square over the measured patch and an equal one beside it, nothing measured there.
    w = hi[0] - lo[0]
    v = np.array([[lo[0], lo[1], z], [hi[0], lo[1], z], [hi[0], hi[1], z], [lo[0], hi[1], z],
                  [hi[0] + w, lo[1], z], [hi[0] + w, hi[1], z]])
    t = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]])
    area, share = unsupported_area(v, t, [scan], tolerance_m=0.004)       # the points are 5 mm apart
    assert abs(share - 0.5) < 0.01 and area > 0
