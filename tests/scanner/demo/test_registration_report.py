"""The demo's registration report compares camera poses with camera poses, whatever frame a scan's points are in."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from calibration import frames
from calibration.rig_calibration import RigCalibration
from scanner.demo.report import registration_report
from scanner.geometry.turntable_pose import turntable_from_camera


def _calibration(tilt_deg: float) -> RigCalibration:
    from calibration.camera_model import CameraModel

    cam = CameraModel(64, 48, np.array([[50.0, 0, 32], [0, 50, 24], [0, 0, 1]]), np.zeros(5))
    r = frames.rotation_about_axis(np.array([1.0, 0, 0]), np.deg2rad(-110 + tilt_deg))
    return RigCalibration(camera=cam, camera_from_base=frames.make_transform(r, [0.0, 0.05, 0.6]))


def _session(tmp_path, angles):
    (tmp_path / "ground_truth").mkdir()
    for i, a in enumerate(angles):
        (tmp_path / "ground_truth" / f"station_{i:03d}.json").write_text(json.dumps({"true_angle_deg": a}))
    return SimpleNamespace(path=tmp_path, manifest=SimpleNamespace(stations=[SimpleNamespace(index=i)
                                                                             for i in range(len(angles))]))


@pytest.mark.parametrize("registered", [True, False])
def test_a_rectified_scan_frame_is_not_counted_as_a_registration_error(tmp_path, registered):
    angles = [0.0, 45.0, 90.0, 135.0, 180.0, 225.0]
    estimated, true = _calibration(0.0), _calibration(0.03)
    rectified = frames.make_transform(frames.rotation_about_axis(np.array([0, 1.0, 0]), np.deg2rad(0.2)), np.zeros(3))
    corrections = [np.eye(4) for _ in angles]
    scans = [SimpleNamespace(angle_deg=a, turntable_from_camera=turntable_from_camera(estimated.camera_from_base, a)
                             @ rectified) for a in angles]
    reg = SimpleNamespace(corrections=corrections, edges=[], timings_s={}) if registered else None
    out = registration_report(_session(tmp_path, angles), SimpleNamespace(scans=scans, registration=reg),
                              estimated, true)
    initial, refined = out["initial_rotation_error_deg"], out["refined_rotation_error_deg"]
    assert initial["absolute"]["median"] == pytest.approx(0.03, abs=1e-6)
    # No correction: the refined poses are the initial ones (not 0.2 deg off, the rectifying rotation).
    for kind in ("absolute", "relative_to_view0"):
        assert refined[kind] == pytest.approx(initial[kind], abs=1e-6)
