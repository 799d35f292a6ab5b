"""Stereo calibration from the simulated stereo rig's rendered board images, against its true geometry."""

import numpy as np
import pytest

from calibration import frames
from calibration.boards import parse_board
from calibration.stereo import calibrate_stereo, rectify
from drivers.registry import open_rig

pytestmark = pytest.mark.slow
BOARD = "checkerboard:9x7:0.025"


def _grey(image):
    return image if image.ndim == 2 else image.mean(axis=2).astype(np.uint8)


def test_simulated_stereo_pair_recovers_its_true_pose():
    rig = open_rig("sim", camera_width=480, stereo=True, seed=5)
    board = parse_board(BOARD)
    left, right = [], []
    with rig:
        rig.operator.use_board(BOARD)
        rig.projector.show(np.full(rig.projector.resolution[::-1], 255, np.uint8))   # light the board
        for i in range(10):
            rig.operator.place_board(i)
            left.append((f"pose_{i}.png", _grey(rig.camera.capture().image)))
            right.append((f"pose_{i}.png", _grey(rig.cameras["right"].capture().image)))
        rig.operator.remove_board()
        truth = rig.ground_truth.calibration().stereo
    result = calibrate_stereo(left, right, board)
    est = frames.make_transform(result.R, np.asarray(result.T).ravel())
    rel = frames.invert(truth.right_from_camera) @ est
    assert frames.rotation_angle_deg(rel[:3, :3]) < 0.1
    t_true = truth.right_from_camera[:3, 3]
    assert np.linalg.norm(est[:3, 3] - t_true) < 0.002 * np.linalg.norm(t_true) + 5e-4   # < 0.8 mm of 150 mm
    rect = rectify(result)
    assert rect.vertical_disparity_rms_px < 0.2
