"""Calibration files that cannot be used give one clear error, not a traceback."""

import json

import cv2
import numpy as np
import pytest

from calibration.errors import ScannerError
from calibration.opencv_storage import read_opencv
from calibration.rig_calibration import RigCalibration


def test_rig_calibration_missing_a_key_names_the_file(tmp_path):
    path = tmp_path / "rig.json"
    path.write_text(json.dumps({"format": "scanner-rig-calibration", "version": 1,
                                "camera": {"width": 640, "height": 480}}))      # no K, no poses
    with pytest.raises(ScannerError, match="incomplete or malformed"):
        RigCalibration.load(path)


def _opencv_file(path, *, dist, t=None):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.asarray(dist, float).reshape(1, -1))
    if t is not None:
        fs.write("R", np.eye(3))
        fs.write("T", np.asarray(t, float).reshape(3, 1))
    fs.release()


def test_thin_prism_distortion_is_refused(tmp_path):
    path = tmp_path / "cam.yaml"
    _opencv_file(path, dist=[-0.1, 0.01, 0, 0, 0, 0, 0, 0, 0.002, 0, 0, 0])
    with pytest.raises(ScannerError, match="thin-prism"):
        read_opencv(path)


def test_baseline_in_millimetres_is_caught_and_converted_on_request(tmp_path):
    path = tmp_path / "stereo.yaml"
    _opencv_file(path, dist=[0, 0, 0, 0, 0], t=[-60.0, 0.0, 0.0])
    with pytest.raises(ScannerError, match="millimetres"):
        read_opencv(path)
    rig = read_opencv(path, translation_unit="mm")
    assert np.allclose(rig.stereo.right_from_camera[:3, 3], [-0.06, 0, 0])
