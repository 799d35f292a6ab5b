"""The desktop-turntable laser captures (real webcam, green line laser): stripes decode to a plausible cloud.

The laser plane is fitted here from a few of its ``laser_calib_images`` with the
camera of its ``calibration4.yaml``; the turntable's pose comes from the ArUco
markers (DICT_4X4_50, 30 mm) on the platform in ``table_frames/TableCalib.jpg``.
Skipped when ``../shared/data`` is absent.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from calibration import frames
from scanner.decoding.laser_stripe import find_stripe, laser_signal
from scanner.geometry.laser_triangulation import triangulate_pixels
from scanner.geometry.working_volume import WorkingVolume
from scanner.views.laser_sectors import allowed_pixels
from tests.paths import SHARED_DATA

DATA = SHARED_DATA / "laser" / "desktop_turntable"
pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason="real data folder ../shared/data/laser absent")


def _rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


@pytest.fixture(scope="module")
def rig():
    from calibration.opencv_storage import read_opencv
    from scanner.rig_calibration.laser_session import (
        LaserCalibrationOptions,
        calibrate_laser_images,
    )

    camera = read_opencv(DATA / "stored_calib" / "calibration4.yaml", image_size=(640, 480)).camera
    paths = sorted((DATA / "laser_calib_images").glob("*.jpg"))[3::10]
    fit = calibrate_laser_images(paths, camera, options=LaserCalibrationOptions(
        board="checkerboard:8x6:0.04", channel=1, margin_squares=2.0))
    # Turntable frame from the markers: origin at their centre, z along the platform's normal (up).
    grey = cv2.imread(str(DATA / "table_frames" / "TableCalib.jpg"), cv2.IMREAD_GRAYSCALE)
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    corners, ids, _ = detector.detectMarkers(grey)
    assert ids is not None and set(ids.ravel()) == {5, 42, 27, 18}
    h = 0.015
    square = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    centres = np.array([cv2.solvePnP(square, c.reshape(4, 2).astype(np.float64), camera.K, camera.dist,
                                     flags=cv2.SOLVEPNP_IPPE_SQUARE)[2].ravel() for c in corners])
    c0 = centres.mean(axis=0)
    z = np.linalg.svd(centres - c0)[2][2]
    z = z if z @ c0 < 0 else -z                   # up: towards the camera, which looks down on it
    x = centres[0] - c0
    x -= (x @ z) * z
    x /= np.linalg.norm(x)
    camera_from_table = frames.make_transform(np.stack([x, np.cross(z, x), z], axis=1), c0)
    return camera, fit, camera_from_table, corners


def test_laser_plane_fit_quality(rig):
    _, fit, _, _ = rig
    assert fit.residual_mm < 1.0 and fit.inliers.mean() > 0.6
    # The sheet stands roughly upright in front of the camera, some 10-30 cm from its centre.
    assert 0.1 < fit.plane.distance_m < 0.3


def test_laser_line_on_the_platform_lies_on_the_marker_plane(rig):
    camera, fit, camera_from_table, corners = rig
    hull = cv2.convexHull(np.concatenate([c.reshape(4, 2) for c in corners]).astype(np.float32))
    mask = np.zeros(camera.shape, np.uint8)
    cv2.fillConvexPoly(mask, hull.astype(np.int32), 1)
    stripe = find_stripe(laser_signal(_rgb(DATA / "table_frames" / "TableCalib.jpg"), channel=1),
                         allowed=mask.astype(bool))
    xy, _ = stripe.pixels()
    assert len(xy) > 50
    p, _ = triangulate_pixels(camera, xy, fit.plane)
    height = frames.apply(frames.invert(camera_from_table), p)[:, 2]
    # Two independent estimates (laser plane from the board, platform from the markers) agree to a few mm.
    assert np.median(np.abs(height)) < 0.008


def test_scan_frames_decode_to_a_plausible_cloud(rig):
    camera, fit, camera_from_table, _ = rig
    volume = WorkingVolume(radius_m=0.1, height_m=0.2, platform_margin_m=0.004)
    allowed = allowed_pixels(camera, fit.plane, camera_from_table, volume, margin_m=0.0)
    counts, clouds = [], []
    for k in range(1, 321, 10):
        stripe = find_stripe(laser_signal(_rgb(DATA / "scan_frames" / f"step_num{k}.jpg"), channel=1),
                             allowed=allowed)
        p, _ = triangulate_pixels(camera, stripe.pixels()[0], fit.plane)
        clouds.append(frames.apply(frames.invert(camera_from_table), p))
        counts.append(stripe.count)
    counts = np.array(counts)
    assert np.mean(counts > 100) > 0.9                  # the line is found in (nearly) every frame
    cloud = np.concatenate(clouds)
    r = np.hypot(cloud[:, 0], cloud[:, 1])
    # A small figure on a block near the axis: centred, a few cm across, up to ~10 cm tall.
    assert np.median(r) < 0.06
    assert 0.01 < np.median(cloud[:, 2]) < 0.1
    assert np.percentile(cloud[:, 2], 95) < 0.15
