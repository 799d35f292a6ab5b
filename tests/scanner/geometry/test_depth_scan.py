"""Depth images (e.g. an OAK's stereo depth) become range scans that lie on the true surface."""

import numpy as np
import pytest

from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from scanner.geometry.depth_scan import depth_to_range_scan


def test_depth_of_a_tilted_plane_gives_points_and_normals_on_it():
    cam = CameraModel(64, 48, np.array([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]]), np.array([-0.1, 0, 0, 0, 0]))
    n = np.array([0.3, -0.2, -1.0])
    n /= np.linalg.norm(n)
    d = -0.6                                         # plane n . x = d, facing the camera
    rays = cam.pixel_rays().astype(np.float64)
    depth = d / (rays @ n)                           # z of the ray's hit (rays have z = 1)
    depth[:5, :5] = np.nan                           # unknown
    scan = depth_to_range_scan(depth, cam)
    assert scan.valid.sum() > 0.8 * depth.size and not scan.valid[:5, :5].any()
    p = scan.points[scan.valid].astype(np.float64)
    assert np.abs(p @ n - d).max() < 1e-5
    assert np.allclose(scan.normals[scan.valid] @ n, 1.0, atol=1e-3)     # towards the camera
    assert (scan.confidence[scan.valid] > 0).all() and (scan.confidence[~scan.valid] == 0).all()


def test_wrong_size_is_refused():
    cam = CameraModel.from_fov(32, 24, hfov_deg=60)
    with pytest.raises(ScannerError, match="aligned to"):
        depth_to_range_scan(np.ones((10, 10)), cam)
