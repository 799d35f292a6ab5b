"""Calibration with soft lenses: blur keeps views in and widens the uncertainty; real photographs lose none."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration.boards import parse_board
from calibration.intrinsics import calibrate_camera
from sim.rig import open_simulated_rig
from tests.paths import SHARED_DATA

REAL_CHECKER = SHARED_DATA / "laser" / "desktop_turntable" / "camera_calib_images"
REAL_CHARUCO = SHARED_DATA / "calibration" / "charuco_stereo_flir"


def _board_views(*, poses: int, **options):
    """White-lit views of the hand-held board on a simulated rig, and the rig's true camera model."""
    rig = open_simulated_rig(seed=2, **options)
    operator = rig.operator
    views = []
    with rig:
        operator.print_board("checkerboard:9x7:0.025")
        spec = operator.measured_board()
        operator.use_board(spec)
        for i in range(poses):
            operator.place_board(i)
            rig.projector.show(np.full((768, 1024), 255, np.uint8))
            rig.camera.capture()                            # the frame a late projector may still owe
            views.append((f"pose{i}", rig.camera.capture().image))
        truth = rig.ground_truth.camera_model()
    return views, parse_board(spec), truth


@pytest.fixture(scope="module")
def soft_and_sharp():
    return {blur: calibrate_camera(*_board_views(poses=9, camera_width=480, profile="realistic",
                                                 camera_blur_px=blur)[:2]) for blur in (0.5, 1.5)}


def test_a_camera_with_1_5_px_of_blur_keeps_every_view_and_its_uncertainty_grows(soft_and_sharp):
    sharp, soft = soft_and_sharp[0.5], soft_and_sharp[1.5]
    for r in (sharp, soft):
        assert set(r.rejected.values()) <= {"board not found"}, r.rejected
    assert set(soft.per_view_rms_px) == set(sharp.per_view_rms_px) and len(soft.per_view_rms_px) >= 7
    # Edges of about 4 px (1.5 px sigma) where the old limit of 3 px rejected every view.
    assert min(soft.sharpness_px.values()) > 3.0 > max(sharp.sharpness_px.values())
    # The uncertainty follows the residuals (a blurred view's wider corner window wins back most of the
    # precision blur costs), and the two estimates agree within it.
    assert soft.std["fx"] / soft.rms_px == pytest.approx(sharp.std["fx"] / sharp.rms_px, rel=0.3)
    assert abs(soft.camera.K[0, 0] - sharp.camera.K[0, 0]) < 3 * np.hypot(soft.std["fx"], sharp.std["fx"])


def _plain_opencv_per_view(images, board) -> dict[str, float]:
    """Per-view RMS of OpenCV's plain calibration (its tutorial's pipeline) over every view it finds."""
    obj, img, names = [], [], []
    for name, im in images:
        if board.spec.startswith("checkerboard"):
            ok, c = cv2.findChessboardCorners(im, board.pattern_size, None)
            if not ok:
                continue
            c = cv2.cornerSubPix(im, c, (11, 11), (-1, -1),
                                 (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3))
            obj.append(board.corner_points().astype(np.float32))
        else:
            det = board.detect(im)
            if det is None:
                continue
            c = det.image_points.astype(np.float32).reshape(-1, 1, 2)
            obj.append(det.object_points.astype(np.float32))
        img.append(c)
        names.append(name)
    out = cv2.calibrateCameraExtended(obj, img, images[0][1].shape[::-1], None, None)
    return dict(zip(names, np.asarray(out[-1]).ravel()))


@pytest.mark.parametrize("folder, spec", [
    (REAL_CHECKER, "checkerboard:8x6:0.04"),
    (REAL_CHARUCO / "left", "charuco:25x18:0.0075:0.0056:DICT_5X5_1000")])
def test_real_photographs_lose_no_view_opencv_fits_within_its_typical_residual(folder, spec):
    if not folder.is_dir():
        pytest.skip(f"real data {folder} is absent")
    images = [(f.name, cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)) for f in sorted(folder.iterdir())
              if f.suffix in (".jpg", ".png")]
    result = calibrate_camera(images, parse_board(spec))
    plain = _plain_opencv_per_view(images, result.board)
    typical = 2.0 * float(np.median(list(plain.values())))
    kept = [name for name, rms in plain.items() if rms <= typical]
    assert len(kept) >= 0.8 * len(plain)
    assert not set(kept) & set(result.rejected), result.rejected


@pytest.fixture(scope="module")
def real_checker():
    """The desktop turntable's real checkerboard photographs, their board and plain calibration (None: absent)."""
    if not REAL_CHECKER.is_dir():
        return None
    images = [(f.name, cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)) for f in sorted(REAL_CHECKER.glob("*.jpg"))]
    board = parse_board("checkerboard:8x6:0.04")
    return images, board, calibrate_camera(images, board)


def _statistics(result) -> dict:
    per_view = np.array(list(result.per_view_rms_px.values()))
    return {"rms": result.rms_px, "spread": per_view.max() / np.median(per_view),
            "dropped": set(result.rejected.values()) - {"board not found"}}


def test_a_board_seen_through_the_simulated_lens_calibrates_as_real_photographs_do(real_checker):
    views, board, truth = _board_views(poses=12, camera_width=640, profile="realistic")
    sim = calibrate_camera(views, board)
    got = _statistics(sim)
    # Measured at 640 pixels: RMS 0.045 px over 12 views, the worst view 1.3x the median; the lens's
    # higher-order and thin-prism terms bias fx by -0.26% against the best five-coefficient fit to the
    # whole image (7 of its own standard deviations): a model that does not fit, as on real lenses.
    assert not got["dropped"] and len(sim.per_view_rms_px) >= 10
    assert 0.5 * 0.045 < got["rms"] < 2 * 0.045 and got["spread"] < 2.5
    fx_error = sim.camera.K[0, 0] / truth.K[0, 0] - 1
    assert abs(fx_error) < 2 * 0.0026 and abs(fx_error) > 3 * sim.std["fx"] / sim.camera.K[0, 0]
    assert sim.residual_field.count.sum() == sum(len(d) for d in sim.detections.values())
    if real_checker is None:
        return
    # The real 640x480 webcam photographs of the desktop turntable: every view kept, RMS 0.14 px, the
    # worst view 2.0x the median. The simulated views are cleaner (no JPEG, no hand shake): within 4x.
    real = _statistics(real_checker[2])
    assert not real["dropped"] and real["rms"] / 4 < got["rms"] < real["rms"] and got["spread"] <= 2 * real["spread"]
    # The README: on these photographs the residual field's systematic part is 2-3x what noise would
    # leave, because the printed board is not flat (measured 0.047 px against 0.025 px: 1.9x).
    field = real_checker[2].residual_field
    assert 1.4 < field.systematic_rms_px / field.noise_rms_px < 4.0


def test_the_board_shape_can_be_estimated_and_a_real_print_is_not_flat(real_checker):
    from calibration.intrinsics import IntrinsicsOptions
    from tests.calibration.synth import board_poses, render_board
    from tests.calibration.test_intrinsics import CAM, CHECKER

    views = [(f"v{i}.png", render_board(CAM, CHECKER, p, seed=i)) for i, p in
             enumerate(board_poses(CHECKER, CAM, 8, seed=4))]
    flat = calibrate_camera(views, CHECKER, options=IntrinsicsOptions(refine_board=True))
    assert flat.board_points is not None and flat.board_flatness_mm() < 0.3      # measured 0.15 mm: noise
    assert flat.quality()["board_refined"] and flat.detections["v0.png"].object_points is not None
    if real_checker is None:
        return
    images, board, plain = real_checker
    shaped = calibrate_camera(images, board, options=IntrinsicsOptions(refine_board=True))
    # Measured: the real print is 1.0 mm from flat; RMS 0.140 -> 0.096 px; the field's structure goes.
    assert shaped.board_flatness_mm() == pytest.approx(1.0, rel=0.5)
    assert shaped.rms_px < 0.8 * plain.rms_px
    assert shaped.residual_field.systematic_rms_px < 0.6 * plain.residual_field.systematic_rms_px
