"""Projector calibration on simulated correspondences with known truth.

The decoded maps are made the way a perfect structured-light decoder would see them: every
camera pixel's ray meets the board plane and the hit is projected into the true projector;
decoding noise is added, black squares do not decode, and corners get detection noise.
"""

import numpy as np
import pytest

from calibration import frames
from calibration.boards import BoardDetection, parse_board
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.projector_calibration import (
    ProjectorCalibrationOptions,
    ProjectorView,
    calibrate_projector,
    corners_in_projector,
)

BOARD = parse_board("checkerboard:8x6:0.02")
CAMERA = CameraModel(400, 320, [[560.0, 0, 201.5], [0, 561.0, 158.0], [0, 0, 1]], [-0.05, 0.02, 4e-4, -3e-4, 0])
PROJECTOR = CameraModel(1024, 768, [[1206.0, 0, 511.5], [0, 1206.0, 383.5], [0, 0, 1]],
                        [-0.02, 0.005, -2e-4, 1e-4, 0])
CAMERA_FROM_PROJECTOR = frames.make_transform(frames.rotation_about_axis([0, 1, 0], np.deg2rad(-20)),
                                              [0.27, 0.0, 0.035])


def _poses(count, seed=0):
    rng = np.random.default_rng(seed)
    w_m, h_m = BOARD.pattern_size_m
    out = []
    for _ in range(count):
        tilt = frames.rotation_about_axis(rng.normal(size=3) * [1, 1, 0.3], np.deg2rad(rng.uniform(15, 40)))
        centre = np.array([rng.uniform(-0.04, 0.06), rng.uniform(-0.03, 0.03), rng.uniform(0.33, 0.45)])
        out.append(frames.make_transform(tilt, centre - tilt @ [w_m / 2, h_m / 2, 0]))
    return out


def _view(name, camera_from_board, *, seed=0, map_noise_px=0.15, corner_noise_px=0.05):
    rng = np.random.default_rng(seed)
    rays = CAMERA.pixel_rays().reshape(-1, 3).astype(np.float64)
    r, t = camera_from_board[:3, :3], camera_from_board[:3, 3]
    s = (r[:, 2] @ t) / (rays @ r[:, 2])
    p_cam = rays * s[:, None]
    p_board = (p_cam - t) @ r
    w_m, h_m = BOARD.pattern_size_m
    sq = BOARD.square_m
    on = (p_board[:, 0] > -sq) & (p_board[:, 0] < w_m + sq) & (p_board[:, 1] > -sq) & (p_board[:, 1] < h_m + sq)
    col = np.floor(p_board[:, 0] / sq)
    row = np.floor(p_board[:, 1] / sq)
    black = (col >= 0) & (col < BOARD.squares[0]) & (row >= 0) & (row < BOARD.squares[1]) & ((row + col) % 2 == 0)
    uv, z = PROJECTOR.project(frames.apply(frames.invert(CAMERA_FROM_PROJECTOR), p_cam))
    ok = on & ~black & (z > 0) & (uv[:, 0] > -0.5) & (uv[:, 0] < 1023.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < 767.5)
    uv = uv + rng.normal(0, map_noise_px, uv.shape)
    uv[~ok] = np.nan
    px = uv[:, 0].reshape(CAMERA.shape)
    py = uv[:, 1].reshape(CAMERA.shape)
    obj = BOARD.corner_points()
    img, _ = CAMERA.project(frames.apply(camera_from_board, obj))
    img = img + rng.normal(0, corner_noise_px, img.shape)
    det = BoardDetection(np.arange(len(obj)), img, obj)
    return ProjectorView(name, det, px, py)


def _true_projector_points(camera_from_board):
    obj = BOARD.corner_points()
    uv, _ = PROJECTOR.project(frames.apply(frames.invert(CAMERA_FROM_PROJECTOR) @ camera_from_board, obj))
    return uv


def test_local_homographies_put_corners_where_the_projector_sees_them():
    pose = _poses(1, seed=4)[0]
    view = _view("p", pose, seed=1, corner_noise_px=0.0)
    ok, pts, reasons = corners_in_projector(view.detection, view.projector_x, view.projector_y)
    assert ok.sum() >= 40, reasons
    err = np.linalg.norm(pts[ok] - _true_projector_points(pose)[ok], axis=1)
    # Hundreds of pixels with 0.15 px decoding noise per corner: far below the noise of one pixel.
    assert np.median(err) < 0.05 and err.max() < 0.2


def test_corner_without_decoded_surroundings_is_dropped_with_its_reason():
    pose = _poses(1, seed=4)[0]
    view = _view("p", pose, seed=1)
    x, y = view.detection.image_points[10]
    px = view.projector_x.copy()
    px[int(y) - 6:int(y) + 7, int(x) - 6:int(x) + 7] = np.nan     # a shadow over one corner
    ok, _, reasons = corners_in_projector(view.detection, px, view.projector_y,
                                          options=ProjectorCalibrationOptions(window_px=6))
    assert not ok[10] and 10 in reasons
    assert "decoded" in reasons[10]


def test_recovers_projector_intrinsics_and_extrinsics():
    views = [_view(f"pose_{i}", p, seed=i) for i, p in enumerate(_poses(12, seed=1))]
    res = calibrate_projector(views, CAMERA, (1024, 768))
    k, kt = res.projector.K, PROJECTOR.K
    assert abs(k[0, 0] / kt[0, 0] - 1) < 0.003 and abs(k[1, 1] / kt[1, 1] - 1) < 0.003
    assert abs(k[0, 2] - kt[0, 2]) < 2.0 and abs(k[1, 2] - kt[1, 2]) < 2.0
    rel = frames.invert(CAMERA_FROM_PROJECTOR) @ res.camera_from_projector
    assert frames.rotation_angle_deg(rel[:3, :3]) < 0.05
    assert np.linalg.norm(res.camera_from_projector[:3, 3] - CAMERA_FROM_PROJECTOR[:3, 3]) < 1e-3
    q = res.quality()
    assert q["views_used"] == 12 and 0 < q["rms_px"] < 0.2
    assert set(q["per_view_rms_px"]["pose_0"]) == {"camera", "projector"}
    assert set(q["std"]) >= {"fx", "fy", "cx", "cy"}


def test_too_few_poses_is_a_clear_error():
    views = [_view(f"pose_{i}", p, seed=i) for i, p in enumerate(_poses(2, seed=1))]
    with pytest.raises(ScannerError, match="usable projector pose"):
        calibrate_projector(views, CAMERA, (1024, 768))


def test_pose_the_projector_does_not_light_is_named():
    views = [_view(f"pose_{i}", p, seed=i) for i, p in enumerate(_poses(3, seed=1))]
    dark = views[1]
    views[1] = ProjectorView(dark.name, dark.detection, np.full(CAMERA.shape, np.nan), dark.projector_y)
    with pytest.raises(ScannerError, match="pose_1: only 0 of 48 corners"):
        calibrate_projector(views, CAMERA, (1024, 768))


def test_maps_of_the_wrong_size_are_refused():
    v = _view("pose_0", _poses(1)[0])
    small = ProjectorView("pose_0", v.detection, v.projector_x[::2, ::2], v.projector_y[::2, ::2])
    with pytest.raises(ScannerError, match="full resolution"):
        calibrate_projector([small] * 3, CAMERA, (1024, 768))
