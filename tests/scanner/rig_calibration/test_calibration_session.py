"""A whole calibration session on a small simulated rig, checked against the simulator's truth."""

import json

import numpy as np
import pytest

from calibration import frames
from calibration.errors import ScannerError
from drivers.registry import open_rig
from scanner.demo.calibration_compare import compare_calibrations
from scanner.rig_calibration.session import (
    CalibrationSessionOptions,
    TerminalOperator,
    run_calibration_session,
)

WIDTH = 400
OPTIONS = CalibrationSessionOptions(hand_poses=12, turntable_angles_deg=(-50.0, -25.0, 0.0, 25.0, 50.0),
                                    grey_levels=(0, 32, 64, 128, 192, 255))


def _rig(seed=1):
    rig = open_rig("sim", camera_width=WIDTH, seed=seed)
    assert rig.operator is not None          # the sim backend brings its operator
    return rig


class _MissesPose:
    """An operator who holds pose 3 out of the camera's view."""

    def __init__(self, inner):
        self.inner = inner

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def place_board(self, pose_index):
        self.inner.place_board(pose_index)
        if pose_index == 3:
            w = self.inner._world
            w.set_board(w.board.texture, pixels_per_m=w.board.pixels_per_m, margin_m=w.board.margin_m,
                        pose=frames.make_transform(np.eye(3), [5.0, 0.0, 0.0]), frame="rig")


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    folder = tmp_path_factory.mktemp("calibration")
    rig = _rig()
    with rig:
        cal = run_calibration_session(folder, rig, operator=_MissesPose(rig.operator), options=OPTIONS)
        truth = rig.ground_truth.calibration()
    return folder, cal, truth


def test_session_recovers_the_true_rig(session):
    _, cal, truth = session
    c = compare_calibrations(cal, truth)
    assert cal.source == "estimated"
    # A 400-pixel camera (0.31 of full resolution): thresholds scaled from the full-resolution targets.
    for dev, pp_px in (("camera", 1.0), ("projector", 2.0)):
        assert abs(c[dev]["fx"]["error_percent"]) < 0.3 and abs(c[dev]["fy"]["error_percent"]) < 0.3, c[dev]
        assert abs(c[dev]["cx"]["error_px"]) < pp_px and abs(c[dev]["cy"]["error_px"]) < pp_px, c[dev]
    assert c["camera_from_projector"]["rotation_error_deg"] < 0.1
    assert c["camera_from_projector"]["translation_error_mm"] < 1.0
    assert c["turntable"]["axis_direction_error_deg"] < 0.1
    # A pixel of this camera spans 1.4 mm at the axis; the axis point within 1.5 of them.
    assert c["turntable"]["axis_point_error_mm"] < 2.0 and abs(c["turntable"]["platform_height_error_mm"]) < 2.0, \
        c["turntable"]
    # The simulated projector is linear (gamma 1); the camera encodes with gamma 1/2.2.
    assert cal.projector_gamma == pytest.approx(1.0, abs=0.05)
    assert cal.quality["projector_response"]["camera_gamma"] == pytest.approx(1 / 2.2, abs=0.02)
    assert cal.projector_response.shape == (256,)


def test_pose_without_the_board_is_left_out_and_named(session):
    _, cal, _ = session
    assert cal.quality["camera"]["rejected"]["view_003"] == "board not found"
    assert "view_003" not in cal.quality["projector"]["per_view_rms_px"]


def test_every_frame_is_on_disk_and_the_result_is_reused(session):
    folder, cal, _ = session
    n_gray = 2 + 2 * (10 + 10)          # white, black, 10 column and 10 row bits with inverses
    assert len(list((folder / "poses" / "frames" / "view_000").glob("*.png"))) == n_gray
    assert len(json.loads((folder / "response" / "response.json").read_text())["levels"]) == 6
    stamps = {p: p.stat().st_mtime_ns for p in folder.rglob("*.png")}
    rig = _rig()
    with rig:
        again = run_calibration_session(folder, rig, options=OPTIONS)
    assert {p: p.stat().st_mtime_ns for p in folder.rglob("*.png")} == stamps
    assert np.allclose(again.projector.K, cal.projector.K)


def test_interrupted_session_resumes_and_other_settings_are_refused(session, tmp_path):
    folder, cal, _ = session
    # Copy the frames but not the result and drop one pose's record: only that pose is captured again.
    import shutil
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    (copy / "rig_calibration.json").unlink()
    redo = max(cal.quality["camera"]["per_view_rms_px"])      # a pose the calibration used
    (copy / "poses" / "frames" / redo / "view.json").unlink()
    kept = {p: p.stat().st_mtime_ns for p in (copy / "poses" / "frames" / "view_001").glob("*.png")}
    rig = _rig()
    with rig:
        again = run_calibration_session(copy, rig, options=OPTIONS)
        with pytest.raises(ScannerError, match="other settings"):
            run_calibration_session(copy, rig, options=CalibrationSessionOptions(hand_poses=4))
    assert {p: p.stat().st_mtime_ns for p in (copy / "poses" / "frames" / "view_001").glob("*.png")} == kept
    assert (copy / "poses" / "frames" / redo / "view.json").exists()
    assert redo in again.quality["camera"]["per_view_rms_px"]
    assert np.allclose(again.camera.K, cal.camera.K, rtol=1e-6)     # the same frames again


def test_rig_without_an_operator_is_a_clear_error(tmp_path):
    rig = open_rig("sim", camera_width=64, seed=0)
    rig.operator = None
    with rig, pytest.raises(ScannerError, match="no operator"):
        run_calibration_session(tmp_path / "c", rig, options=OPTIONS)


def test_terminal_operator_prompts_for_each_pose():
    asked, shown = [], []
    op = TerminalOperator(prompt=asked.append, show=shown.append)
    op.use_board("checkerboard:9x7:0.025")
    op.place_board(0)
    op.place_on_platform(flat=True)
    assert "checkerboard:9x7:0.025" in shown[0]
    assert "Pose 1" in asked[0] and "flat" in asked[1]


def test_calibrate_commands_read_the_session_layout(session, tmp_path, capsys):
    from scanner.cli import main

    folder, cal, truth = session
    cam_json = tmp_path / "cam.json"
    cal.save(cam_json)
    out = tmp_path / "rig.json"
    assert main(["calibrate", "turntable", str(folder), "--board", OPTIONS.board, "--calibration", str(cam_json),
                 "--board-thickness-mm", "3", "--out", str(out)]) == 0
    assert "residuals" in capsys.readouterr().out
    from calibration.rig_calibration import RigCalibration
    rig = RigCalibration.load(out)
    c = compare_calibrations(rig, truth)
    assert c["turntable"]["axis_direction_error_deg"] < 0.1 and rig.quality["turntable"]["views_used"] == 5
    assert main(["calibrate", "projector", str(tmp_path / "nothing"), "--board", OPTIONS.board,
                 "--projector-size", "1024x768", "--out", str(out)]) == 2
    assert "no poses/ folder" in capsys.readouterr().err
    assert main(["calibrate", "turntable", str(folder), "--board", OPTIONS.board, "--calibration",
                 str(tmp_path / "missing.json"), "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
