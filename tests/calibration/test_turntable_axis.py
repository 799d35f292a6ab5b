"""Turntable axis from board poses solved from noisy corners, against the rig's true geometry."""

import numpy as np
import pytest

from calibration import frames
from calibration.boards import BoardDetection, parse_board
from calibration.errors import ScannerError
from calibration.turntable_axis import TurntableView, board_pose, fit_turntable_axis, pairs_apart
from sim.rig_config import SimRigConfig

BOARD = parse_board("checkerboard:9x6:0.02")
CONFIG = SimRigConfig().scaled(480)
CAMERA = CONFIG.camera_model()
CAMERA_FROM_BASE = CONFIG.camera_from_base()
THICKNESS_M = 0.003


def _standing_board():
    """turntable_from_board: the board standing on the platform, leaning back 15 deg, facing -y."""
    w_m, h_m = BOARD.pattern_size_m
    x = np.array([1.0, 0, 0])
    y = frames.rotation_about_axis(x, np.deg2rad(-15)) @ np.array([0, 0, -1.0])   # down the board
    z = np.cross(x, y)
    r = np.stack([x, y, z], axis=1)
    top_left = np.array([-w_m / 2, 0.02, 0.03]) - r @ [0, h_m, 0]
    return frames.make_transform(r, top_left)


def _flat_board():
    w_m, h_m = BOARD.pattern_size_m
    r = np.diag([1.0, -1.0, -1.0])                       # printed face up: board +z points down
    return frames.make_transform(r, [-w_m / 2, h_m / 2, THICKNESS_M])


def _detection(camera_from_board, rng, noise_px=0.1):
    obj = BOARD.corner_points()
    img, _ = CAMERA.project(frames.apply(camera_from_board, obj))
    return BoardDetection(np.arange(len(obj)), img + rng.normal(0, noise_px, img.shape), obj)


def _views(reported, *, error_deg=0.05, seed=0):
    rng = np.random.default_rng(seed)
    board = _standing_board()
    out = []
    for a in reported:
        true = a + rng.normal(0, error_deg)
        pose = board_pose(_detection(CAMERA_FROM_BASE @ frames.rotation_z(true) @ board, rng), CAMERA)
        out.append(TurntableView(f"angle_{a:+.0f}", float(a), pose, BOARD.corner_points()))
    return out


def test_axis_point_and_base_frame_match_the_truth():
    rng = np.random.default_rng(5)
    views = _views(np.linspace(-60, 60, 7))
    flat = board_pose(_detection(CAMERA_FROM_BASE @ _flat_board(), rng), CAMERA)
    res = fit_turntable_axis(views, platform_camera_from_board=flat, board_thickness_m=THICKNESS_M)
    true_axis = CAMERA_FROM_BASE[:3, 2]
    angle = np.rad2deg(np.arccos(np.clip(res.direction @ true_axis, -1, 1)))
    assert angle < 0.1
    # The axis point (on the platform surface) within a millimetre, at 0.75 m with a 480-px camera.
    offset = res.point - CAMERA_FROM_BASE[:3, 3]
    across = offset - (offset @ true_axis) * true_axis
    assert np.linalg.norm(across) < 1e-3 and abs(offset @ true_axis) < 1.5e-3
    rel = frames.invert(CAMERA_FROM_BASE) @ res.camera_from_base
    assert frames.rotation_angle_deg(rel[:3, :3]) < 0.15
    q = res.quality()
    assert q["residual_rms_mm"] < 0.5 and q["views_used"] == 7
    # The fitted turns follow the reported ones to the turntable's error (0.05 deg) plus noise.
    assert q["angle_error_rms_deg"] < 0.15
    assert q["platform_normal_angle_deg"] < 0.5


def test_views_in_the_other_order_give_the_same_upward_axis():
    views = _views(np.linspace(60, -60, 7), seed=2)
    res = fit_turntable_axis(views)
    assert res.direction @ CAMERA_FROM_BASE[:3, 2] > 0.9999


def test_too_few_views_or_too_small_a_turn_is_a_clear_error():
    with pytest.raises(ScannerError, match="3 or more angles"):
        fit_turntable_axis(_views([0.0, 30.0]))
    with pytest.raises(ScannerError, match="span only"):
        fit_turntable_axis(_views([0.0, 5.0, 10.0]))


def test_a_board_that_slipped_is_detected():
    views = _views(np.linspace(-60, 60, 5))
    slipped = views[2]
    moved = slipped.camera_from_board @ frames.make_transform(frames.rotation_about_axis([0, 0, 1], 0.6), [0, 0, 0])
    views[2] = TurntableView(slipped.name, slipped.angle_deg, moved, slipped.object_points)
    with pytest.raises(ScannerError, match="did not move"):
        fit_turntable_axis(views)


@pytest.mark.parametrize("sense", [1.0, -1.0])
def test_a_whole_revolution_of_a_flat_board_gives_the_axis(sense):
    """Views all round (to 359 deg; turns measured in (-180, 180] are unwrapped), reported either way."""
    rng = np.random.default_rng(3)
    board = frames.make_transform(np.eye(3), [0.01, 0.03, 0.0]) @ _flat_board()    # off the axis
    reported = np.array([0.0, 80.0, 160.0, 240.0, 320.0, 359.0])
    views = []
    for a in reported:
        pose = board_pose(_detection(CAMERA_FROM_BASE @ frames.rotation_z(sense * a) @ board, rng), CAMERA)
        views.append(TurntableView(f"angle_{a:.0f}", float(sense * a), pose, BOARD.corner_points()))
    res = fit_turntable_axis(views, platform_camera_from_board=views[0].camera_from_board,
                             board_thickness_m=THICKNESS_M)
    assert np.rad2deg(np.arccos(np.clip(res.direction @ CAMERA_FROM_BASE[:3, 2], -1, 1))) < 0.1
    q = res.quality()
    assert q["angle_error_rms_deg"] < 0.1
    assert abs(q["fitted_angles_deg"]["angle_359"] - sense * 359.0) < 0.2


def test_pairs_apart():
    angles = np.arange(16) * 22.5
    assert pairs_apart(angles, 180.0) == [(k, k + 8) for k in range(8)]
    adjacent = pairs_apart(angles, 22.5)
    assert len(adjacent) == 16 and (0, 15) in adjacent       # round the turn
    assert pairs_apart([0.0, 181.0, 90.0], 180.0) == [(0, 1)]   # within half the mean spacing (60 deg)
    assert pairs_apart([0.0], 180.0) == []
