"""Camera intrinsics: recovered truth on synthetic views, rejected views, bad inputs, and real photographs."""


import cv2
import numpy as np
import pytest

from calibration.boards import parse_board
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.intrinsics import IntrinsicsOptions, calibrate_camera
from tests.calibration.synth import board_poses, render_board
from tests.paths import SHARED_DATA

CAM = CameraModel(640, 480, [[600, 0, 318], [0, 602, 243], [0, 0, 1]], [-0.25, 0.08, 0.001, -0.0005, 0.0])
CHECKER = parse_board("checkerboard:9x6:0.03")
DATA = SHARED_DATA
REAL = DATA / "laser" / "desktop_turntable"


@pytest.fixture(scope="module")
def checker_views():
    poses = board_poses(CHECKER, CAM, 10, seed=1)
    return [(f"v{i}.png", render_board(CAM, CHECKER, p, seed=i)) for i, p in enumerate(poses)]


def test_checkerboard_recovers_the_camera(checker_views):
    r = calibrate_camera(checker_views, CHECKER)
    k = r.camera.K
    assert k[0, 0] == pytest.approx(600, rel=2e-3) and k[1, 1] == pytest.approx(602, rel=2e-3)
    assert k[0, 2] == pytest.approx(318, abs=1.0) and k[1, 2] == pytest.approx(243, abs=1.0)
    assert r.camera.dist[0] == pytest.approx(-0.25, abs=0.02)
    assert r.rms_px < 0.1 and r.camera.rms_px == r.rms_px
    assert not r.rejected and len(r.per_view_rms_px) == 10
    # the stated uncertainty is honest: the truth is within a few standard deviations
    assert abs(k[0, 0] - 600) < 5 * r.std["fx"] + 0.2
    q = r.quality()
    assert set(q) >= {"rms_px", "per_view_rms_px", "std", "rejected", "coverage"}
    assert 0 < q["coverage"] <= 1


def test_charuco_recovers_the_camera():
    b = parse_board("charuco:9x7:0.03:0.022:DICT_5X5_100")
    views = [(f"c{i}.png", render_board(CAM, b, p, seed=i)) for i, p in enumerate(board_poses(b, CAM, 6, seed=2))]
    r = calibrate_camera(views, b)
    assert r.camera.K[0, 0] == pytest.approx(600, rel=3e-3)
    assert r.camera.K[0, 2] == pytest.approx(318, abs=1.5)
    assert r.rms_px < 0.15


def test_bad_views_are_left_out_with_reasons(checker_views):
    # a view warped by a wave of 3 px: its corners fit no pinhole camera
    ys, xs = np.mgrid[0:480, 0:640].astype(np.float32)
    wavy = cv2.remap(checker_views[9][1], xs + 3 * np.sin(ys / 15), ys, cv2.INTER_LINEAR)
    views = list(checker_views[:7]) + [
        ("blank.png", np.full((480, 640), 120, np.uint8)),
        ("blurred.png", render_board(CAM, CHECKER, board_poses(CHECKER, CAM, 1, seed=7)[0], blur_px=3.0)),
        ("wavy.png", wavy)]
    r = calibrate_camera(views, CHECKER)
    assert r.rejected["blank.png"] == "board not found"
    assert r.rejected["wavy.png"].startswith("outlier: view RMS")
    # A blurred but consistent view stays in (its edges are wider, its residuals judged against that).
    assert "blurred.png" in r.per_view_rms_px and r.sharpness_px["blurred.png"] > 2 * r.sharpness_px["v0.png"]
    assert r.camera.K[0, 0] == pytest.approx(600, rel=3e-3)
    # Asked for, a sharpness limit still leaves blurred views out, saying so.
    strict = calibrate_camera(views, CHECKER, options=IntrinsicsOptions(max_sharpness_px=3.0))
    assert strict.rejected["blurred.png"].startswith("blurred (sharpness")


def test_too_few_views_lists_why(checker_views):
    views = list(checker_views[:2]) + [("empty.png", np.zeros((480, 640), np.uint8))]
    with pytest.raises(ScannerError, match=r"only 2 usable view\(s\) of 3.*empty.png: board not found"):
        calibrate_camera(views, CHECKER)


def test_mixed_sizes_name_the_odd_files(checker_views):
    views = list(checker_views[:4]) + [("small.png", cv2.resize(checker_views[4][1], (320, 240)))]
    with pytest.raises(ScannerError, match=r"small.png \(320x240\)"):
        calibrate_camera(views, CHECKER)


def test_poor_coverage_gives_a_hint(checker_views):
    # a camera whose board always sits in the middle
    cam = CameraModel(1280, 960, [[1200, 0, 640], [0, 1200, 480], [0, 0, 1]])
    poses = board_poses(CHECKER, cam, 4, seed=3, distance_m=1.3, max_tilt_deg=30)
    views = [(f"m{i}.png", render_board(cam, CHECKER, p, seed=i, supersample=1)) for i, p in enumerate(poses)]
    r = calibrate_camera(views, CHECKER)
    assert r.coverage < 0.6 and "add views with the board near the corners" in r.hint


def _reference_rms(images, board):
    """OpenCV's plain calibration (classic detector, 11x11 cornerSubPix) on every detected view."""
    obj, img = [], []
    for im in images:
        ok, c = cv2.findChessboardCorners(im, board.pattern_size, None)
        if ok:
            c = cv2.cornerSubPix(im, c, (11, 11), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3))
            obj.append(board.corner_points().astype(np.float32))
            img.append(c)
    rms, k, *_ = cv2.calibrateCamera(obj, img, images[0].shape[::-1], None, None)
    return rms, k


def test_real_checkerboard_photographs_match_the_reference():
    folder = REAL / "camera_calib_images"
    if not folder.is_dir():
        pytest.skip("real data ../shared/data is absent")
    files = sorted(folder.glob("*.jpg"))
    images = [(f.name, cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)) for f in files]
    board = parse_board("checkerboard:8x6:0.04")
    r = calibrate_camera(images, board)
    k = r.camera.K
    stored = {"fx": 620.27, "fy": 618.61, "cx": 322.95, "cy": 239.42}  # that project's calibration4.yaml
    got = {"fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2]}
    for name, ref in stored.items():
        assert got[name] == pytest.approx(ref, rel=0.005), name
    ref_rms, ref_k = _reference_rms([im for _, im in images], board)
    assert r.rms_px <= 1.1 * ref_rms
    assert k[0, 0] == pytest.approx(ref_k[0, 0], rel=0.005)


def test_charuco_layout_is_settled_so_partial_views_get_true_ids():
    from dataclasses import replace

    from calibration.frames import make_transform

    printed = parse_board("charuco:8x6:0.03:0.022:DICT_5X5_100")   # even rows: the layouts differ
    printed = replace(printed, legacy=True)                          # a board made by OpenCV < 4.6
    poses = board_poses(printed, CAM, 7, seed=21)
    for i in (4, 5, 6):   # push the board half out of the image: partial views
        x, _, z = (poses[i] @ [0.12, 0.09, 0, 1])[:3]             # board centre to the image edge
        edge_x = ((600.0 if x > 0 else 40.0) - 318) / 600 * z
        poses[i] = make_transform(np.eye(3), [edge_x - x, 0, 0]) @ poses[i]
    views = [(f"p{i}.png", render_board(CAM, printed, p, seed=i)) for i, p in enumerate(poses)]
    r = calibrate_camera(views, replace(printed, legacy=None))
    assert r.board.legacy is True
    for i in (4, 5, 6):
        assert len(r.detections[f"p{i}.png"]) < 0.8 * len(printed.corner_points())
        assert np.linalg.norm(r.camera_from_board[f"p{i}.png"][:3, 3] - poses[i][:3, 3]) < 0.003
