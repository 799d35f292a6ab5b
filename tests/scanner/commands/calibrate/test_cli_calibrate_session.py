"""``scanner calibrate session``: a whole rig calibrated through its rig file, as on real hardware."""

import json

import numpy as np
import pytest

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from drivers.registry import open_rig
from scanner.cli import main
from scanner.rig_calibration.session import TerminalOperator

RIG = """
[camera]
backend = "sim"
[projector]
backend = "sim"
[turntable]
backend = "sim"
[laser]
backend = "sim"
[sim]
camera_width = 480
seed = 2
"""


@pytest.mark.slow
def test_session_command_calibrates_the_rig_file(tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG)
    out = tmp_path / "cal.json"
    assert main(["calibrate", "session", "--rig", str(rig), "--out", str(out), "--poses", "8", "--lasers"]) == 0
    assert "projector latency: 0" in capsys.readouterr().out
    cal = RigCalibration.load(out)
    truth = open_rig("sim", camera_width=480, seed=2).ground_truth.calibration()
    assert cal.source == "estimated" and cal.projector_latency_frames == 0
    assert abs(cal.camera.K[0, 0] / truth.camera.K[0, 0] - 1) < 0.005
    assert abs(cal.projector.K[0, 0] / truth.projector.K[0, 0] - 1) < 0.005
    axis_err = np.degrees(np.arccos(np.clip(cal.camera_from_base[:3, 2] @ truth.camera_from_base[:3, 2], -1, 1)))
    assert axis_err < 0.2
    assert len(cal.laser_planes) == 2
    for est, true in zip(cal.laser_planes, truth.laser_planes):
        assert np.degrees(np.arccos(min(1.0, abs(est.normal @ true.normal)))) < 0.2
    frames = json.loads((tmp_path / "cal-frames" / "session.json").read_text())
    assert frames["settings"]                       # the frames are kept: a re-run resumes


def test_terminal_operator_without_input_is_a_clear_error():
    def no_input(_text):
        raise EOFError
    with pytest.raises(ScannerError, match="interactive terminal"):
        TerminalOperator(prompt=no_input, show=lambda *_: None).place_board(0)


LASER_RIG = """
[camera]
backend = "sim"
[turntable]
backend = "sim"
[laser]
backend = "sim"
[sim]
camera_width = 480
seed = 4
[sim.options]
ambient = 0.5          # the room's light: a laser rig has no projector to light the board
"""


@pytest.mark.slow
def test_a_laser_rig_without_projector_is_calibrated_too(tmp_path, capsys):
    """A Ciclop-like rig: camera and axis from board poses under room light, then the laser planes."""
    rig = tmp_path / "laser.toml"
    rig.write_text(LASER_RIG)
    out = tmp_path / "cal.json"
    assert main(["calibrate", "session", "--rig", str(rig), "--out", str(out), "--poses", "8", "--lasers"]) == 0
    # Every step of the session showed its progress (8 hand-held poses, 7 on the turntable, 1 flat).
    err = capsys.readouterr().err
    for line in ("calibration session: board views: 16/16 views, done in", "calibration: estimating: 2/2 steps",
                 "laser calibration: board views: 10/10 poses, done in", "laser calibration: stripes on the board"):
        assert line in err, err
    cal = RigCalibration.load(out)
    truth = open_rig("sim", camera_width=480, seed=4, ambient=0.5).ground_truth.calibration()
    assert cal.projector is None and len(cal.laser_planes) == 2
    assert abs(cal.camera.K[0, 0] / truth.camera.K[0, 0] - 1) < 0.005
    axis_err = np.degrees(np.arccos(np.clip(cal.camera_from_base[:3, 2] @ truth.camera_from_base[:3, 2], -1, 1)))
    assert axis_err < 0.2
    for est, true in zip(cal.laser_planes, truth.laser_planes):
        assert np.degrees(np.arccos(min(1.0, abs(est.normal @ true.normal)))) < 0.2
