"""Property tests: calibration JSON, OpenCV YAML/XML and board files a user hands in, damaged.

Each starts from a file our own writer produced (:meth:`RigCalibration.save`,
:func:`write_opencv`, a board JSON) and is damaged by :mod:`tests.bad_files`: values of another
type or shape, NaN and inf, huge numbers, keys removed, bytes cut or changed. The reader must
give a calibration whose numbers are usable (finite, positive focal lengths and image sizes,
rigid poses) or one ScannerError naming the file.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("hypothesis")
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from calibration.boards import parse_board  # noqa: E402
from calibration.camera_model import CameraModel  # noqa: E402
from calibration.errors import ScannerError  # noqa: E402
from calibration.frames import make_transform  # noqa: E402
from calibration.opencv_storage import read_opencv, write_opencv  # noqa: E402
from calibration.rig_calibration import LaserPlane, RigCalibration, StereoPair  # noqa: E402
from tests.bad_files import bad_json, byte_mutation, check_reader, line_mutation, number_mutation  # noqa: E402


def _rig() -> RigCalibration:
    camera = CameraModel(640, 480, np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]),
                         np.array([-0.1, 0.01, 0, 0, 0]), 0.3)
    right = CameraModel(640, 480, np.array([[610.0, 0, 318], [0, 610, 242], [0, 0, 1]]), np.zeros(5))
    rig = RigCalibration(camera=camera, projector=CameraModel(800, 600, np.array([[900.0, 0, 400], [0, 900, 300],
                                                                                   [0, 0, 1]]), np.zeros(5)),
                         camera_from_projector=make_transform(np.eye(3), [0.1, 0, 0]),
                         camera_from_base=make_transform(np.eye(3), [0, 0.05, 0.6]), source="test",
                         projector_gamma=2.2, projector_latency_frames=2,
                         laser_planes=[LaserPlane(np.array([0.6, 0, 0.8]), 0.3, 0.1)],
                         stereo=StereoPair(right, make_transform(np.eye(3), [0.08, 0, 0])))
    rig.quality["camera"] = {"rms_px": 0.3}
    return rig


def _is_usable_camera(camera: CameraModel) -> None:
    assert camera.width >= 1 and camera.height >= 1
    assert np.isfinite(camera.K).all() and camera.K[0, 0] > 0 and camera.K[1, 1] > 0
    assert np.isfinite(camera.dist).all()


def _is_rigid(pose) -> None:
    pose = np.asarray(pose)
    assert pose.shape == (4, 4) and np.isfinite(pose).all()
    assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-3)


def _is_usable_rig(rig: RigCalibration) -> None:
    _is_usable_camera(rig.camera)
    _is_rigid(rig.camera_from_base)
    if rig.projector is not None:
        _is_usable_camera(rig.projector)
        _is_rigid(rig.camera_from_projector)
    if rig.stereo is not None:
        _is_usable_camera(rig.stereo.right)
        _is_rigid(rig.stereo.right_from_camera)
    for plane in rig.laser_planes:
        assert np.isfinite(plane.normal).all() and abs(np.linalg.norm(plane.normal) - 1) < 1e-3
        assert np.isfinite(plane.distance_m)
    if rig.projector_gamma is not None:
        assert np.isfinite(rig.projector_gamma) and rig.projector_gamma > 0


RIG_DICT = _rig().to_dict()


def _case(name: str, data: bytes) -> tuple[tempfile.TemporaryDirectory, Path]:
    tmp = tempfile.TemporaryDirectory()
    path = Path(tmp.name) / name
    path.write_bytes(data)
    return tmp, path


@given(data=bad_json(RIG_DICT))
def test_damaged_calibration_json_gives_a_usable_calibration_or_a_clear_error(data):
    tmp, path = _case("rig.json", data)
    with tmp:
        check_reader(RigCalibration.load, path, check_result=_is_usable_rig)


def _opencv_bytes(suffix: str) -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        write_opencv(_rig(), Path(tmp) / f"cam{suffix}")
        return (Path(tmp) / f"cam{suffix}").read_bytes()


OPENCV = {s: _opencv_bytes(s) for s in (".yaml", ".xml")}


def _opencv_mutations(data: bytes):
    return st.one_of(number_mutation(data), number_mutation(data), line_mutation(data), byte_mutation(data))


@pytest.mark.parametrize("suffix", [".yaml", ".xml"])
@given(data=st.data())
def test_damaged_opencv_files_give_a_usable_calibration_or_a_clear_error(suffix, data):
    tmp, path = _case(f"cam{suffix}", data.draw(_opencv_mutations(OPENCV[suffix])))
    with tmp:
        check_reader(lambda p: read_opencv(p, translation_unit="mm"), path, check_result=_is_usable_rig)


@pytest.mark.parametrize("rows, cols, data", [(3, 2, "600., 0., 320., 0., 600., 240."),
                                              (2, 2, "600., 0., 0., 600."),
                                              (3, 3, "600., 0., 320., 0., 600., 240., 0., 0."),
                                              (3, 3, "600., 0., 320., 0., 600., 240., 0., 0., 1., 5."),
                                              (4_000_000_000, 3, "600., 0., 320."),       # OpenCV would allocate
                                              (200_000, 200_000, "1.")])                  # hundreds of GB
def test_a_matrix_with_the_wrong_number_of_elements_is_named(tmp_path, rows, cols, data):
    """The issue's example: an OpenCV YAML whose camera matrix holds the wrong number of elements."""
    path = tmp_path / "cam.yaml"
    path.write_text(f"%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
                    f"   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {data} ]\n")
    error = check_reader(read_opencv, path)
    assert isinstance(error, ScannerError) and "camera_matrix" in str(error)


BOARDS = {"checker.json": {"type": "checkerboard", "inner_corners": [8, 6], "square_m": 0.04},
          "charuco.json": {"type": "charuco", "squares": [10, 7], "square_m": 0.02, "marker_m": 0.015,
                           "dictionary": "DICT_5X5_1000"}}


@pytest.mark.parametrize("name", list(BOARDS))
@given(data=st.data())
def test_damaged_board_files_give_a_board_or_a_clear_error(name, data):
    tmp, path = _case(name, data.draw(bad_json(BOARDS[name])))

    def usable(board) -> None:
        assert len(board.corner_points()) >= 4 and np.isfinite(board.corner_points()).all()
        assert min(board.pattern_size_m) > 0 and np.isfinite(board.pattern_size_m).all()

    with tmp:
        check_reader(parse_board, path, check_result=usable)
