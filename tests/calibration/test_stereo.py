"""Stereo pairs: R and T recovered from a synthetic pair; the real ChArUco pairs calibrate plausibly."""


import cv2
import numpy as np
import pytest

from calibration.boards import parse_board
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.frames import make_transform, rotation_about_axis, rotation_angle_deg
from calibration.rig_calibration import RigCalibration
from calibration.stereo import calibrate_stereo, rectify
from tests.calibration.synth import board_poses, render_board
from tests.paths import SHARED_DATA

LEFT = CameraModel(640, 480, [[600, 0, 318], [0, 602, 243], [0, 0, 1]], [-0.2, 0.05, 0, 0, 0])
RIGHT = CameraModel(640, 480, [[610, 0, 325], [0, 611, 238], [0, 0, 1]], [-0.15, 0.03, 0, 0, 0])
RIGHT_FROM_LEFT = make_transform(rotation_about_axis([0.1, 1, 0.05], np.deg2rad(-4)), [-0.08, 0.002, 0.003])
BOARD = parse_board("charuco:9x7:0.03:0.022:DICT_5X5_100")
REAL = SHARED_DATA / "calibration" / "charuco_stereo_flir"


def _pair_views(count=5):
    poses = []
    for p in board_poses(BOARD, LEFT, 60, seed=3):
        q = RIGHT_FROM_LEFT @ p
        pix, _ = RIGHT.project(BOARD.corner_points() @ q[:3, :3].T + q[:3, 3])
        if np.all((pix > 5) & (pix < [635, 475])):
            poses.append(p)
        if len(poses) == count:
            break
    left = [(f"{i}.png", render_board(LEFT, BOARD, p, seed=i)) for i, p in enumerate(poses)]
    right = [(f"{i}.png", render_board(RIGHT, BOARD, RIGHT_FROM_LEFT @ p, seed=50 + i)) for i, p in enumerate(poses)]
    return left, right


def test_synthetic_pair_recovers_r_and_t(tmp_path):
    left, right = _pair_views()
    r = calibrate_stereo(left, right[::-1], BOARD)   # matched by name, not order
    assert rotation_angle_deg(r.R.T @ RIGHT_FROM_LEFT[:3, :3]) < 0.15
    assert np.linalg.norm(r.T - RIGHT_FROM_LEFT[:3, 3]) < 0.001
    assert r.rms_px < 0.15
    x = np.array([300.0, 200.0, 1.0])  # E and F agree with R, T: a point's epipolar constraint holds
    p_left = np.linalg.inv(r.left_camera.K) @ x * 0.7
    p_right = r.R @ p_left + r.T
    xr = r.right_camera.K @ (p_right / p_right[2])
    assert abs(xr @ r.F @ x) / np.linalg.norm((r.F @ x)[:2]) < 1e-6
    rec = rectify(r)
    assert rec.vertical_disparity_rms_px < 0.2
    assert rec.left_maps[0].shape == (480, 640)
    rig = r.rig_calibration(rec)
    rig.save(tmp_path / "rig.json")
    back = RigCalibration.load(tmp_path / "rig.json")
    assert np.allclose(back.stereo.right_from_camera, r.right_from_camera)
    assert back.quality["stereo"]["rectified_vertical_disparity_rms_px"] == rec.vertical_disparity_rms_px


def test_unmatched_image_counts_are_an_error():
    left = [(f"{i}.png", np.zeros((480, 640), np.uint8)) for i in range(3)]
    right = [(f"r{i}.png", np.zeros((480, 640), np.uint8)) for i in range(2)]
    with pytest.raises(ScannerError, match="3 left and 2 right images"):
        calibrate_stereo(left, right, BOARD)


def test_real_charuco_pairs_calibrate():
    if not REAL.is_dir():
        pytest.skip("real data ../shared/data is absent")
    board = parse_board("charuco:25x18:0.0075:0.0056:DICT_5X5_1000")
    def load(side):
        return [(f.name, cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)) for f in sorted((REAL / side).glob("*.png"))]
    r = calibrate_stereo(load("left"), load("right"), board)
    rec = rectify(r)
    print(f"left rms {r.left.rms_px:.3f} right rms {r.right.rms_px:.3f} stereo rms {r.rms_px:.3f} px, "
          f"baseline {np.linalg.norm(r.T) * 1000:.1f} mm, vertical disparity rms "
          f"{rec.vertical_disparity_rms_px:.3f} max {rec.vertical_disparity_max_px:.3f} px")
    assert r.left.rms_px < 0.5 and r.right.rms_px < 0.5 and r.rms_px < 0.5
    assert len(r.per_pair_rms_px) >= 10
    assert 0.01 < np.linalg.norm(r.T) < 0.2              # a desktop stereo rig
    assert rotation_angle_deg(r.R) < 20
    assert rec.vertical_disparity_rms_px < 0.5
