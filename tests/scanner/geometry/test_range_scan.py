"""Range scans survive a round trip through their file; a damaged file is a clear error."""

import numpy as np
import pytest

from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from scanner.geometry.range_scan import RangeScan


def _scan(seed=0):
    rng = np.random.default_rng(seed)
    cam = CameraModel(33, 21, [[30, 0, 16], [0, 30, 10], [0, 0, 1]], [0.01, 0, 0, 0, 0])
    valid = rng.random((21, 33)) > 0.3
    points = np.where(valid[..., None], rng.random((21, 33, 3)), np.nan).astype(np.float32)
    normals = np.where(valid[..., None], rng.random((21, 33, 3)), 0).astype(np.float32)
    conf = np.where(valid, rng.random((21, 33)), 0).astype(np.float32)
    pose = np.eye(4)
    pose[:3, 3] = [0.1, -0.2, 0.3]
    return RangeScan(points, valid, conf, normals, cam, pose, 22.5)


def test_round_trip(tmp_path):
    scan = _scan()
    scan.save(tmp_path / "s.npz")
    back = RangeScan.load(tmp_path / "s.npz")
    assert np.array_equal(back.valid, scan.valid)
    assert np.array_equal(back.points[scan.valid], scan.points[scan.valid])
    assert np.isnan(back.points[~scan.valid]).all()
    assert np.array_equal(back.normals, scan.normals) and np.array_equal(back.confidence, scan.confidence)
    assert np.array_equal(back.turntable_from_camera, scan.turntable_from_camera) and back.angle_deg == 22.5
    assert np.array_equal(back.camera.K, scan.camera.K) and back.camera.shape == scan.camera.shape


def test_damaged_file_is_a_clear_error(tmp_path):
    path = tmp_path / "s.npz"
    _scan().save(path)
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ScannerError, match="re-run"):
        RangeScan.load(path)


def test_world_points_follow_the_pose():
    scan = _scan()
    p, _n, c = scan.world_points()
    assert np.allclose(p, scan.points[scan.valid] + [0.1, -0.2, 0.3], atol=1e-6)
    assert len(c) == scan.count
