"""Board specs, the board frame, textures at true scale, and sub-pixel detection against ground truth."""

import json

import cv2
import numpy as np
import pytest

from calibration.boards import CharucoBoard, CheckerBoard, board_sharpness, parse_board
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from tests.calibration.synth import board_poses, render_board

CAM = CameraModel(640, 480, [[600, 0, 318], [0, 602, 243], [0, 0, 1]], [-0.2, 0.05, 0.0005, -0.0003, 0])


def test_specs_parse_to_boards_with_canonical_specs(tmp_path):
    b = parse_board("checkerboard:8x6:0.04")
    assert isinstance(b, CheckerBoard) and (b.cols, b.rows, b.square_m) == (8, 6, 0.04)
    assert parse_board(b.spec).spec == b.spec
    c = parse_board("charuco:25x18:0.0075:0.0056:DICT_5X5_1000")
    assert isinstance(c, CharucoBoard) and (c.squares_x, c.squares_y) == (25, 18)
    assert c.pattern_size_m == pytest.approx((0.1875, 0.135))
    f = tmp_path / "board.json"
    f.write_text(json.dumps({"type": "charuco", "squares": [25, 18], "square_m": 0.0075, "marker_m": 0.0056,
                             "dictionary": "DICT_5X5_1000"}))
    assert parse_board(f).spec == c.spec
    f.write_text(json.dumps({"type": "checkerboard", "inner_corners": [8, 6], "square_m": 0.04}))
    assert parse_board(str(f)).spec == b.spec


@pytest.mark.parametrize("spec", ["checkerboard:8x6", "chess:8x6:0.04", "checkerboard:8x6:-1",
                                  "charuco:5x5:0.04:0.05:DICT_4X4_50", "charuco:5x5:0.04:0.03:DICT_NOPE",
                                  "checkerboard:8x6:0.04:0.03:DICT_4X4_50", "missing_board.json",
                                  "charuco:30x30:0.01:0.007:DICT_4X4_50"])
def test_wrong_spec_says_both_forms(spec):
    with pytest.raises(ScannerError) as e:
        parse_board(spec)
    msg = str(e.value)
    assert "\n" not in msg
    if "dictionary" not in msg and "DICT_4X4_50 has too few" not in msg:
        assert "checkerboard:COLSxROWS:SQUARE_M" in msg and "charuco:" in msg


def test_checkerboard_frame_and_ids():
    b = CheckerBoard(5, 4, 0.03)
    pts = b.corner_points()
    assert pts.shape == (20, 3)
    r, c = 2, 3
    assert pts[r * 5 + c] == pytest.approx([(c + 1) * 0.03, (r + 1) * 0.03, 0])


def test_texture_mapping_is_true_scale():
    b = CheckerBoard(5, 4, 0.03)
    ppm, margin = 1000.0, 0.01
    tex = b.texture(pixels_per_m=ppm, margin_m=margin)
    assert tex.shape == (round((0.15 + 0.02) * ppm), round((0.18 + 0.02) * ppm))
    def at(x, y):  # texture pixel whose centre is nearest board point (x, y)
        return tex[round((y + margin) * ppm - 0.5), round((x + margin) * ppm - 0.5)]
    assert at(0.015, 0.015) == 0          # first square black
    assert at(0.045, 0.015) == 255        # its right neighbour white
    assert at(0.045, 0.045) == 0
    assert at(-0.005, 0.05) == 255        # margin
    assert b.texture_origin_m(margin) == (-margin, -margin)


@pytest.mark.parametrize("spec", ["checkerboard:7x5:0.03", "checkerboard:8x6:0.03"])
def test_checkerboard_detection_on_texture_and_turned_texture(spec):
    b = parse_board(spec)
    ppm, margin = 800.0, 0.03
    tex = cv2.GaussianBlur(b.texture(pixels_per_m=ppm, margin_m=margin), (0, 0), 0.8)
    d = b.detect(tex)
    expected = (d.object_points[:, :2] + margin) * ppm - 0.5
    assert np.abs(d.image_points - expected).max() < 0.05
    assert np.array_equal(d.ids, np.arange(b.rows * b.cols))
    if (b.rows + b.cols) % 2 == 1:   # no half-turn symmetry: the ids follow the board, not the image
        turned = tex[::-1, ::-1]
        d2 = b.detect(turned)
        h, w = tex.shape
        back = np.column_stack([w - 1 - d2.image_points[:, 0], h - 1 - d2.image_points[:, 1]])
        assert np.abs(back - expected).max() < 0.05


@pytest.mark.parametrize("legacy", [False, True])
def test_charuco_texture_detection_ids_follow_the_board_frame(legacy):
    b = CharucoBoard(6, 4, 0.03, 0.022, "DICT_5X5_100")
    ppm, margin = 900.0, 0.02
    tex = b.texture(pixels_per_m=ppm, margin_m=margin, legacy=legacy)
    d = b.detect(tex)
    assert d.legacy_layout is legacy
    assert len(d) == 15
    expected = (b.corner_points()[d.ids, :2] + margin) * ppm - 0.5
    assert np.abs(d.image_points - expected).max() < 0.1


def test_detection_through_a_camera_is_subpixel():
    for spec in ("checkerboard:9x6:0.03", "charuco:9x7:0.03:0.022:DICT_5X5_100"):
        b = parse_board(spec)
        pose = board_poses(b, CAM, 1, seed=4)[0]
        d = b.detect(render_board(CAM, b, pose, seed=1))
        truth, _ = CAM.project(d.object_points @ pose[:3, :3].T + pose[:3, 3])
        err = np.linalg.norm(d.image_points - truth, axis=1)
        assert np.sqrt(np.mean(err ** 2)) < 0.1, spec
        assert len(d) >= 0.9 * len(b.corner_points())


def test_no_board_and_sharpness():
    b = parse_board("checkerboard:9x6:0.03")
    assert b.detect(np.full((240, 320), 128, np.uint8)) is None
    assert parse_board("charuco:9x7:0.03:0.022:DICT_5X5_100").detect(np.full((240, 320), 128, np.uint8)) is None
    pose = board_poses(b, CAM, 1, seed=5)[0]
    sharp = render_board(CAM, b, pose, blur_px=0.5)
    blurred = render_board(CAM, b, pose, blur_px=2.5)
    s1, s2 = (board_sharpness(im, b, b.detect(im)) for im in (sharp, blurred))
    assert s1 < 3.0 < s2
