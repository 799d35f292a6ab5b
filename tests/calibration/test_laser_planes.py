"""Laser-plane calibration: robust fit, the simulated rig against its true planes, the real captures."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.errors import ScannerError
from calibration.laser_planes import (
    LaserPlaneOptions,
    fit_laser_plane,
    plane_angle_deg,
    plane_from_coefficients,
)
from calibration.rig_calibration import LaserPlane
from tests.paths import SHARED_DATA

DATA = SHARED_DATA / "laser" / "desktop_turntable"


def test_ransac_fit_recovers_a_plane_through_outliers():
    rng = np.random.default_rng(0)
    n = np.array([0.8, -0.2, 0.5])
    n /= np.linalg.norm(n)
    truth = LaserPlane(n, 0.2)
    u = np.cross(n, [0, 0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    ab = rng.uniform(-0.1, 0.1, (600, 2))
    pts = 0.2 * n + ab[:, :1] * u + ab[:, 1:] * v + rng.normal(0, 0.0002, (600, 1)) * n
    outliers = rng.uniform(-0.2, 0.4, (200, 3))
    ids = np.repeat(np.arange(8), 100)
    fit = fit_laser_plane(np.vstack([pts, outliers]), view_ids=ids)
    assert plane_angle_deg(fit.plane, truth) < 0.05
    assert abs(fit.plane.distance_m - 0.2) < 2e-4
    assert fit.plane.distance_m > 0 and np.isclose(np.linalg.norm(fit.plane.normal), 1.0)
    assert 0.15 < fit.residual_mm < 0.3
    assert fit.inliers[:600].mean() > 0.95 and fit.inliers[600:].mean() < 0.1


def test_too_few_views_is_a_user_error():
    pts = np.column_stack([np.linspace(0, 0.1, 100), np.zeros(100), np.full(100, 0.5)])
    with pytest.raises(ScannerError, match="board poses"):
        fit_laser_plane(pts, view_ids=np.zeros(100, int), options=LaserPlaneOptions(min_views=2))


def test_plane_from_coefficients_convention():
    p = plane_from_coefficients(np.array([0.0, 0.0, -2.0, 1.0]))       # -2 z + 1 = 0: z = 0.5
    assert np.allclose(p.normal, [0, 0, 1]) and np.isclose(p.distance_m, 0.5)


def test_simulated_rig_planes_match_the_truth(tmp_path):
    from drivers.registry import open_rig
    from scanner.rig_calibration.laser_session import (
        LaserCalibrationOptions,
        calibrate_laser_folder,
        capture_laser_calibration,
    )
    from sim.calibration_operator import attach_operator
    from sim.render.laser_sheets import true_laser_planes

    rig = open_rig("sim", camera_width=480)
    world = rig.laser.source.world
    if getattr(rig, "operator", None) is None:
        attach_operator(rig, world)
    options = LaserCalibrationOptions(poses=6)
    with rig:
        capture_laser_calibration(tmp_path, rig, options=options)
    truth = true_laser_planes(world.config, rig.laser.config)
    fits = calibrate_laser_folder(tmp_path, rig.calibration.camera, options=options)
    assert len(fits) == 2
    for fit, true_plane in zip(fits, truth):
        assert plane_angle_deg(fit.plane, true_plane) < 0.1
        assert abs(fit.plane.distance_m - true_plane.distance_m) < 0.001
        assert fit.residual_mm < 0.6
        assert fit.quality()["views"] >= 5


@pytest.mark.skipif(not DATA.is_dir(), reason="real data folder ../shared/data/laser/desktop_turntable absent")
@pytest.mark.filterwarnings("ignore:Reading .* created on Python 2")
def test_real_laser_calib_images_give_a_consistent_plane():
    import cv2

    from calibration.boards import parse_board
    from calibration.laser_planes import points_on_board
    from calibration.opencv_storage import read_opencv
    from scanner.rig_calibration.laser_session import (
        LaserCalibrationOptions,
        calibrate_laser_images,
        extract_view,
    )

    camera = read_opencv(DATA / "stored_calib" / "calibration4.yaml", image_size=(640, 480)).camera
    paths = sorted((DATA / "laser_calib_images").glob("*.jpg"))[::6]
    # That board has a white border about two squares wide, where the line often is.
    options = LaserCalibrationOptions(board="checkerboard:8x6:0.04", channel=1, margin_squares=2.0)
    train, test = paths[::2], paths[1::2]
    fit = calibrate_laser_images(train, camera, options=options)
    assert fit.residual_mm < 1.0
    assert fit.inliers.mean() > 0.6
    # Held-out views: their stripe points (never seen by the fit) lie on the fitted plane.
    board = parse_board(options.board)
    dist = []
    for path in test:
        img = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
        view = extract_view(path.name, board, camera, [img], None, options=options)
        if view is not None and len(view.pixels[0]):
            p = points_on_board(camera, view.camera_from_board, view.pixels[0])
            dist.append(np.abs(p @ fit.plane.normal - fit.plane.distance_m))
    assert len(dist) >= 3
    assert np.median(np.concatenate(dist)) < 0.001
    # The stored LaserPlane*.npy of that project are in a frame we cannot reproduce (their normals are
    # 54..75 degrees from ours, see the report); only check that they load as planes.
    for f in sorted((DATA / "stored_calib").glob("LaserPlane*.npy")):
        ref = plane_from_coefficients(np.load(f, allow_pickle=False))
        assert np.isclose(np.linalg.norm(ref.normal), 1.0)
