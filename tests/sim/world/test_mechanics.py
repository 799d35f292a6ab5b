"""The turntable's wobble, runout and drive error, and the board as printed (scale, bow), in the truth."""

from __future__ import annotations

import numpy as np
import pytest

from calibration import frames
from calibration.boards import parse_board
from sim.rig_config import SimRigConfig
from sim.world.board import BoardProp
from sim.world.mechanics import drive_error_deg, rig_from_turntable


def test_a_perfect_axis_is_exactly_a_rotation():
    cfg = SimRigConfig()
    assert np.array_equal(rig_from_turntable(cfg, 37.0), frames.rotation_z(37.0))
    assert drive_error_deg(cfg, 37.0) == 0.0


def test_wobble_and_runout_are_zero_at_home_and_bounded_and_not_a_fixed_tilt():
    cfg = SimRigConfig(turntable_wobble_deg=0.05, turntable_runout_mm=0.1)
    np.testing.assert_allclose(rig_from_turntable(cfg, 0.0), np.eye(4), atol=1e-15)
    tilts, shifts, axes = [], [], []
    for a in np.arange(0, 720, 15.0):
        pose = rig_from_turntable(cfg, a) @ frames.rotation_z(-a)      # what is left after the turn
        tilts.append(frames.rotation_angle_deg(pose[:3, :3]))
        shifts.append(np.linalg.norm(pose[:3, 3]) * 1e3)
        axes.append(pose[:3, :3] @ [0, 0, 1.0])
    assert max(tilts) == pytest.approx(0.1, rel=0.02) and max(shifts) == pytest.approx(0.2, rel=0.02)
    # The tilt's direction precesses at 0.4 of the platform's turn: after one turn it has not come back.
    assert np.linalg.norm(axes[24] - axes[0]) > 1e-4


def test_turntable_drive_error_is_periodic_in_the_motor_angle(make_rig):
    rig = make_rig(camera_width=64, angle_error_std_deg=0.0, backlash_deg=0.0, turntable_step_error_deg=0.1,
                   turntable_step_error_period_deg=90.0)
    with rig:
        rig.turntable.set_motor(True)
        for angle, error in ((22.5, 0.1), (45.0, 0.0), (67.5, -0.1)):
            rig.turntable.rotate_to(angle)
            assert rig.ground_truth.turntable_angle_deg() - angle == pytest.approx(error, abs=1e-9)


def test_the_truth_follows_the_wobbling_platform(make_rig):
    rig = make_rig(camera_width=64, turntable_wobble_deg=0.3, turntable_runout_mm=1.0)
    gt, world = rig.ground_truth, rig.ground_truth._world
    board = parse_board("checkerboard:5x4:0.02")
    world.set_board(board.texture(pixels_per_m=2000.0), pixels_per_m=2000.0, margin_m=0.0,
                    pose=frames.make_transform(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.003]), frame="turntable")
    with rig:
        rig.turntable.set_motor(True)
        rig.turntable.rotate_to(150.0)
        pose = gt.camera_from_turntable()
        np.testing.assert_allclose(pose @ world.board.frame_from_board, gt.camera_from_board(), atol=1e-12)
        rotation_only = gt.calibration().camera_from_base @ frames.rotation_z(gt.turntable_angle_deg())
        assert np.linalg.norm(pose[:3, 3] - rotation_only[:3, 3]) > 5e-4     # the runout and tilt moved it


def test_the_board_is_printed_at_its_scale_and_measured_by_the_user(make_rig):
    rig = make_rig(camera_width=64, board_print_scale=1.004, board_measure_sigma_mm=0.05, board_bow_mm=0.5)
    operator, world = rig.operator, rig.ground_truth._world
    operator.print_board("checkerboard:9x7:0.025")
    measured = parse_board(operator.measured_board())
    assert measured.square_m == pytest.approx(0.025 * 1.004, abs=3 * 0.05e-3 / 10)
    operator.use_board(operator.measured_board())          # the same print: not printed again
    operator.place_board(0)
    assert world.board.pixels_per_m == pytest.approx(4000.0 / 1.004) and world.board.bow_m == pytest.approx(5e-4)
    operator.use_board("checkerboard:5x4:0.03")            # another layout is another print
    assert operator.measured_board().startswith("checkerboard:5x4:")


def test_a_bowed_board_bulges_at_its_centre():
    flat = np.full((40, 60), 255, np.uint8)
    prop = BoardProp(flat, 200.0, 0.0, 0.003, np.eye(4), "rig", bow_m=0.001)
    centre = np.array([[0.15, 0.1]])
    assert prop.face_height(centre)[0] == pytest.approx(-0.001)
    assert prop.face_height(np.array([[0.0, 0.0]]))[0] == pytest.approx(0.0, abs=1e-12)
    origins = np.array([[0.15, 0.1, -1.0], [0.0001, 0.0001, -1.0]])
    t = prop.face_hits(origins, np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]))
    assert t == pytest.approx([0.999, 1.0], abs=2e-6)
