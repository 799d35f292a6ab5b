"""OpenCV FileStorage import/export: other tools' key names, a real file, round trips, clear errors."""


import cv2
import numpy as np
import pytest

from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.frames import make_transform, rotation_about_axis
from calibration.opencv_storage import read_opencv, write_opencv
from calibration.rig_calibration import RigCalibration, StereoPair
from tests.paths import SHARED_DATA

STORED = (SHARED_DATA / "laser" / "desktop_turntable"
          / "stored_calib" / "calibration4.yaml")
K = np.array([[800.0, 0, 320.5], [0, 805.0, 241.0], [0, 0, 1]])


def _rig(stereo=False):
    rig = RigCalibration(camera=CameraModel(640, 480, K, [0.1, -0.2, 0.001, 0.002, 0.05], rms_px=0.21))
    if stereo:
        right = CameraModel(640, 480, K * [[1.01], [1.01], [1]], [0.05, 0, 0, 0, 0])
        rig.stereo = StereoPair(right, make_transform(rotation_about_axis([0, 1, 0], 0.05), [-0.1, 0, 0.002]),
                                np.eye(3), np.ones((3, 3)))
    return rig


def test_real_file_from_another_project():
    if not STORED.is_file():
        pytest.skip("real data ../shared/data is absent")
    with pytest.raises(ScannerError, match="--image-size"):
        read_opencv(STORED)
    rig = read_opencv(STORED, image_size=(640, 480))
    k = rig.camera.K
    assert (k[0, 0], k[1, 1], k[0, 2], k[1, 2]) == pytest.approx((620.27, 618.61, 322.95, 239.42), abs=0.01)
    assert rig.camera.dist.size == 5 and rig.camera.dist[0] == pytest.approx(0.1137, abs=1e-4)


@pytest.mark.parametrize("suffix", [".yaml", ".xml"])
def test_round_trip(tmp_path, suffix):
    rig = _rig(stereo=True)
    write_opencv(rig, tmp_path / f"c{suffix}")
    back = read_opencv(tmp_path / f"c{suffix}")
    assert np.allclose(back.camera.K, K) and np.allclose(back.camera.dist, rig.camera.dist)
    assert (back.camera.width, back.camera.height) == (640, 480) and back.camera.rms_px == pytest.approx(0.21)
    assert np.allclose(back.stereo.right_from_camera, rig.stereo.right_from_camera)
    assert np.allclose(back.stereo.right.K, rig.stereo.right.K)
    assert np.allclose(back.stereo.F, 1.0)


def test_other_tools_key_names(tmp_path):
    f = tmp_path / "stereo.yml"
    fs = cv2.FileStorage(str(f), cv2.FILE_STORAGE_WRITE)
    fs.write("M1", K)
    fs.write("D1", np.array([[0.1, 0.0, 0.0, 0.0, 0.0]]))
    fs.write("imageSize", np.array([1280.0, 720.0]))
    fs.write("R", np.array([[0.01], [0.02], [0.0]]))   # a rotation vector
    fs.write("T", np.array([[-0.06], [0.0], [0.0]]))
    fs.release()
    rig = read_opencv(f)
    assert (rig.camera.width, rig.camera.height) == (1280, 720)
    assert np.allclose(rig.stereo.right_from_camera[:3, :3], cv2.Rodrigues(np.array([0.01, 0.02, 0.0]))[0])
    assert np.allclose(rig.stereo.right.K, K)      # no M2: the same camera


def test_file_without_camera_matrix_lists_its_keys(tmp_path):
    f = tmp_path / "x.yaml"
    fs = cv2.FileStorage(str(f), cv2.FILE_STORAGE_WRITE)
    fs.write("something", 3)
    fs.write("other_matrix", np.eye(2))
    fs.release()
    with pytest.raises(ScannerError, match="no 3x3 camera matrix.*something, other_matrix"):
        read_opencv(f)
    (tmp_path / "bad.yaml").write_text("camera_matrix: [1, 2\n  ::: nonsense")
    with pytest.raises(ScannerError):
        read_opencv(tmp_path / "bad.yaml")
    with pytest.raises(ScannerError, match="does not exist"):
        read_opencv(tmp_path / "nope.yaml")
