"""``scanner calibrate camera|stereo``, ``scanner board`` and ``scanner calibration``: results and one-line errors."""

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from calibration.boards import parse_board
from calibration.camera_model import CameraModel
from tests.calibration.synth import board_poses, render_board
from tests.paths import ROOT

CAM = CameraModel(480, 360, [[450, 0, 238], [0, 452, 182], [0, 0, 1]], [-0.2, 0.05, 0, 0, 0])
SPEC = "checkerboard:9x6:0.03"


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "scanner.cli", *args], check=False, capture_output=True,
                          text=True, env=env, cwd=ROOT, timeout=300)


def assert_one_line_error(r: subprocess.CompletedProcess, *needles: str) -> None:
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("scanner: error:")
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    folder = tmp_path_factory.mktemp("views")
    board = parse_board(SPEC)
    for i, pose in enumerate(board_poses(board, CAM, 6, seed=11)):
        cv2.imwrite(str(folder / f"v{i}.png"), render_board(CAM, board, pose, seed=i))
    return folder


def test_calibrate_camera_from_a_folder_and_update_existing(views, tmp_path):
    out = tmp_path / "cam.json"
    r = run_cli("calibrate", "camera", str(views), "--board", SPEC, "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "RMS" in r.stdout and "fx" in r.stdout
    d = json.loads(out.read_text())
    assert d["camera"]["K"][0][0] == pytest.approx(450, rel=5e-3)
    assert d["quality"]["camera"]["rms_px"] == d["camera"]["rms_px"] < 0.2
    assert set(d["quality"]["camera"]["per_view_rms_px"]) == {f"v{i}.png" for i in range(6)}
    d["source"] = "kept?"
    d["projector_gamma"] = 2.2
    out.write_text(json.dumps(d))
    out2 = tmp_path / "cam2.json"
    r = run_cli("calibrate", "camera", str(views / "v*.png"), "--board", SPEC, "--out", str(out2),
                "--calibration", str(out))
    assert r.returncode == 0, r.stderr
    assert json.loads(out2.read_text())["projector_gamma"] == 2.2


def test_unreadable_file(views, tmp_path):
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"not a png")
    r = run_cli("calibrate", "camera", str(views), str(bad), "--board", SPEC, "--out", str(tmp_path / "c.json"))
    assert_one_line_error(r, "broken.png", "cannot read image")


def test_images_with_no_board(tmp_path):
    for i in range(4):
        cv2.imwrite(str(tmp_path / f"blank{i}.png"), np.full((360, 480), 90 + i, np.uint8))
    r = run_cli("calibrate", "camera", str(tmp_path), "--board", SPEC, "--out", str(tmp_path / "c.json"))
    assert_one_line_error(r, "only 0 usable view(s) of 4", "blank0.png: board not found")
    assert not (tmp_path / "c.json").exists()


def test_mixed_sizes(views, tmp_path):
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(str(views / "v0.png")), (240, 180)))
    r = run_cli("calibrate", "camera", str(views), str(small), "--board", SPEC, "--out", str(tmp_path / "c.json"))
    assert_one_line_error(r, "small.png (240x180)")


def test_too_few_views(views, tmp_path):
    r = run_cli("calibrate", "camera", str(views / "v0.png"), str(views / "v1.png"), "--board", SPEC,
                "--out", str(tmp_path / "c.json"))
    assert_one_line_error(r, "only 2 usable view(s) of 2", "need 3")


@pytest.mark.parametrize("spec", ["checkerboard:9x6", "chessboard:9x6:0.03"])
def test_wrong_board_spec(views, tmp_path, spec):
    r = run_cli("calibrate", "camera", str(views), "--board", spec, "--out", str(tmp_path / "c.json"))
    assert_one_line_error(r, "checkerboard:COLSxROWS:SQUARE_M", "charuco:")


def test_wrong_board_for_the_images(views, tmp_path):
    r = run_cli("calibrate", "camera", str(views / "v0.png"), "--board", "checkerboard:7x5:0.03",
                "--out", str(tmp_path / "c.json"))
    assert_one_line_error(r, "board not found", "--board")


def test_missing_file(tmp_path):
    r = run_cli("calibrate", "camera", str(tmp_path / "nope.png"), "--board", SPEC, "--out", str(tmp_path / "c.json"))
    assert_one_line_error(r, "nope.png", "does not exist")


def test_board_png_is_true_scale(tmp_path):
    out = tmp_path / "board.png"
    r = run_cli("board", "checkerboard:8x6:0.02", "--out", str(out), "--dpi", "254", "--margin-mm", "5")
    assert r.returncode == 0, r.stderr
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (1500, 1900)           # (7 x 20 mm + 10 mm) and (9 x 20 + 10) at 10 px/mm
    data = out.read_bytes()
    i = data.index(b"pHYs")
    assert int.from_bytes(data[i + 4 : i + 8], "big") == 10000 and data[i + 12] == 1   # dots per metre
    assert "190.0 x 150.0 mm" in r.stdout


def test_calibration_export_import(tmp_path, views):
    out = tmp_path / "cam.json"
    assert run_cli("calibrate", "camera", str(views), "--board", SPEC, "--out", str(out)).returncode == 0
    r = run_cli("calibration", "export", str(out), "--out", str(tmp_path / "cam.yaml"))
    assert r.returncode == 0, r.stderr
    r = run_cli("calibration", "import", str(tmp_path / "cam.yaml"), "--out", str(tmp_path / "back.json"))
    assert r.returncode == 0, r.stderr
    a, b = (json.loads(p.read_text())["camera"] for p in (out, tmp_path / "back.json"))
    assert np.allclose(a["K"], b["K"]) and np.allclose(a["dist"], b["dist"])
    (tmp_path / "empty.yaml").write_text("%YAML:1.0\nfoo: 1\n")
    assert_one_line_error(run_cli("calibration", "import", str(tmp_path / "empty.yaml"), "--out",
                                  str(tmp_path / "x.json")), "no 3x3 camera matrix", "foo")


def test_calibrate_stereo_writes_a_rig_with_the_pair(tmp_path):
    from calibration.frames import make_transform

    board = parse_board("charuco:9x7:0.03:0.022:DICT_5X5_100")
    right_from_left = make_transform(np.eye(3), [-0.06, 0.0, 0.0])
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
    n = 0
    for pose in board_poses(board, CAM, 40, seed=5, max_tilt_deg=25):
        q = right_from_left @ pose
        pix, _ = CAM.project(board.corner_points() @ q[:3, :3].T + q[:3, 3])
        if not np.all((pix > 5) & (pix < [475, 355])):
            continue
        cv2.imwrite(str(tmp_path / "left" / f"{n}.png"), render_board(CAM, board, pose, seed=n))
        cv2.imwrite(str(tmp_path / "right" / f"{n}.png"), render_board(CAM, board, q, seed=90 + n))
        n += 1
        if n == 4:
            break
    out = tmp_path / "rig.json"
    r = run_cli("calibrate", "stereo", "--left", str(tmp_path / "left"), "--right", str(tmp_path / "right"),
                "--board", board.spec, "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "vertical disparity" in r.stdout
    d = json.loads(out.read_text())
    assert np.allclose(np.array(d["stereo"]["right_from_camera"])[:3, 3], [-0.06, 0, 0], atol=0.002)
    assert d["quality"]["stereo"]["rectified_vertical_disparity_rms_px"] < 0.3
