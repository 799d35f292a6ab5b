"""``scanner calibrate laser`` on simulated board images, with and without laser-off images."""

from __future__ import annotations

import pytest

from calibration.laser_planes import plane_angle_deg
from calibration.rig_calibration import RigCalibration
from scanner.cli import main


@pytest.fixture(scope="module")
def captured(tmp_path_factory):
    from drivers.registry import open_rig
    from scanner.rig_calibration.laser_session import (
        LaserCalibrationOptions,
        capture_laser_calibration,
    )
    from sim.calibration_operator import attach_operator
    from sim.render.laser_sheets import true_laser_planes

    folder = tmp_path_factory.mktemp("laser_cal")
    rig = open_rig("sim", camera_width=480)
    if getattr(rig, "operator", None) is None:
        attach_operator(rig, rig.laser.source.world)
    with rig:
        capture_laser_calibration(folder, rig, options=LaserCalibrationOptions(poses=6))
    cal = rig.calibration
    cal.laser_planes = []
    cal.save(folder / "camera.json")
    return folder, true_laser_planes(rig.laser.source.world.config, rig.laser.config)


@pytest.mark.parametrize("with_off", [True, False])
def test_cli_fits_laser_one_from_its_images(captured, with_off, capsys):
    folder, truth = captured
    on = sorted(str(p) for p in folder.glob("pose_*_laser0.png"))
    args = ["calibrate", "laser", *on, "--board", "checkerboard:9x7:0.025",
            "--calibration", str(folder / "camera.json"), "--out", str(folder / f"rig_{with_off}.json")]
    if with_off:
        args += ["--off", *sorted(str(p) for p in folder.glob("pose_*_off.png"))]
    assert main(args) == 0
    assert "RMS residual" in capsys.readouterr().out
    cal = RigCalibration.load(folder / f"rig_{with_off}.json")
    assert len(cal.laser_planes) == 1 and cal.quality["laser"][0]["views"] >= 5
    # Without laser-off images the stripe crosses the board's corners: 0.26-0.31 deg measured on
    # two machines (the last digits of the corner search differ between CPUs), 0.05-0.1 with them.
    assert plane_angle_deg(cal.laser_planes[0], truth[0]) < (0.15 if with_off else 0.4)
    assert abs(cal.laser_planes[0].distance_m - truth[0].distance_m) < (0.001 if with_off else 0.003)


def test_cli_reports_a_missing_plane_index_as_a_user_error(captured, capsys):
    folder, _ = captured
    on = sorted(str(p) for p in folder.glob("pose_*_laser1.png"))
    code = main(["calibrate", "laser", *on, "--board", "checkerboard:9x7:0.025", "--laser-index", "1",
                 "--calibration", str(folder / "camera.json"), "--out", str(folder / "x.json")])
    assert code == 2
    assert "calibrate laser 0 first" in capsys.readouterr().err
    assert not (folder / "x.json").exists()
