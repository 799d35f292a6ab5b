"""The turntable axis from ArUco markers on the platform: rendered images of a known rig, the truth recovered.

The rig is laid out like the desktop-turntable capture (a 640x480 webcam 0.42 m from the axis,
looking down 22 deg; four 30 mm DICT_4X4_50 markers about 75 mm from the axis), but the markers
are placed by hand (not on a perfect cross) and the images are rendered here by warping OpenCV's
own marker images into the view, so detection, layout, axis and sense are all measured on pixels.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration import frames
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.turntable_axis import pairs_apart
from calibration.turntable_markers import (
    corner_agreement,
    corners_in_turntable,
    detect_markers,
    marker_dictionary,
    markers_axis,
    measure_layout,
    plane_scale,
)

CAMERA = CameraModel(640, 480, np.array([[620.0, 0, 321.0], [0, 619.0, 238.0], [0, 0, 1]]))
# The camera 0.42 m from the axis, 0.16 m above the platform, looking at a point 0.03 m up the axis.
TURNTABLE_FROM_CAMERA = frames.look_at([0.02, -0.39, 0.16], [0.0, 0.0, 0.03])
CAMERA_FROM_BASE = frames.invert(TURNTABLE_FROM_CAMERA)
# Hand-placed markers: centre (x, y) in mm on the platform (turntable frame) and in-plane rotation.
MARKERS = {5: ((76.0, 1.5), 2.0), 42: ((-74.0, -2.0), -1.0), 27: ((1.0, -77.0), 0.5), 18: ((-2.5, 75.5), 3.0)}


def _corners_tt(size_m: float) -> dict[int, np.ndarray]:
    """Marker corners on the platform (turntable frame), OpenCV's order, printed side up."""
    h = size_m / 2
    out = {}
    for i, ((x, y), a) in MARKERS.items():
        c, s = np.cos(np.deg2rad(a)), np.sin(np.deg2rad(a))
        # Seen from above, the printed marker's x runs along +x and its y (down the print) along -y.
        local = np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
        r = np.array([[c, -s], [s, c]])
        out[i] = np.column_stack([local @ r.T + [x / 1000, y / 1000], np.zeros(4)])
    return out


def _render(angle_deg: float, *, size_m: float = 0.03, noise: float = 2.0, seed: int = 0) -> np.ndarray:
    """The platform (white) and its markers at a turntable angle, grey uint8.

    Drawn at 4x the resolution with hard edges, then averaged down (each pixel integrates its area),
    a light blur and noise on top.
    """
    f = 4
    hi = (CAMERA.height * f, CAMERA.width * f)

    def to_hi(pix):                                              # pixel centres at f x the resolution
        return (f * (pix + 0.5) - 0.5).astype(np.float32)

    img = np.full(hi, 40, np.float32)
    outline = np.array([[0.11 * np.cos(t), 0.11 * np.sin(t), 0.0] for t in np.linspace(0, 2 * np.pi, 90)])
    camera_from_tt = CAMERA_FROM_BASE @ frames.rotation_z(angle_deg)
    pix, _ = CAMERA.project(frames.apply(camera_from_tt, outline))
    cv2.fillPoly(img, [np.round(to_hi(pix)).astype(np.int32)], 215.0)
    side = 60
    src = np.array([[0, 0], [side, 0], [side, side], [0, side]], np.float32) - 0.5     # the print's outer corners
    for i, corners in _corners_tt(size_m).items():
        marker = cv2.aruco.generateImageMarker(marker_dictionary("DICT_4X4_50"), i, side, borderBits=1)
        dst, _ = CAMERA.project(frames.apply(camera_from_tt, corners))
        h = cv2.getPerspectiveTransform(src, to_hi(dst))
        warped = cv2.warpPerspective(marker.astype(np.float32) / 255.0 * 175 + 40, h, hi[::-1],
                                     flags=cv2.INTER_NEAREST, borderValue=-1)
        img = np.where(warped >= 0, warped, img)
    img = cv2.resize(img, (CAMERA.width, CAMERA.height), interpolation=cv2.INTER_AREA)
    img = cv2.GaussianBlur(img, (0, 0), 0.6)
    img += np.random.default_rng(seed).normal(0, noise, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


ANGLES = [0.0, 88.9, 178.9, 268.9, 358.9]


@pytest.fixture(scope="module")
def views():
    return [(f"step_{k}", a, detect_markers(_render(a, seed=k))) for k, a in enumerate(ANGLES)]


def test_markers_are_found_where_they_project(views):
    corners = _corners_tt(0.03)
    errors, outward = [], []
    for (_, angle, det) in views:
        assert sorted(det) == sorted(MARKERS)
        for i, c in det.items():
            truth, _ = CAMERA.project(frames.apply(CAMERA_FROM_BASE @ frames.rotation_z(angle), corners[i]))
            errors.append(np.linalg.norm(c - truth, axis=1))
            away = (truth - truth.mean(axis=0)) / np.linalg.norm(truth - truth.mean(axis=0), axis=1, keepdims=True)
            outward.append(np.einsum("ij,ij->i", c - truth, away))
    errors = np.concatenate(errors)
    # Measured: median 0.21 px, max 0.64 px, and no bias (OpenCV's SUBPIX alone: 0.35 px inwards).
    assert np.median(errors) < 0.35 and errors.max() < 1.0
    assert abs(np.mean(np.concatenate(outward))) < 0.1


def test_layout_is_measured_not_assumed(views):
    layout, poses, rms = measure_layout([d for _, _, d in views], CAMERA, size_m=0.03)
    assert all(p is not None for p in poses) and max(rms) < 0.5         # measured 0.31 px
    truth = np.array([MARKERS[i][0] for i in layout.ids]) / 1000
    got = np.array([layout.centres[i] for i in layout.ids])
    # Same shape up to the layout frame's gauge (a rigid motion in the plane): compare distances.
    d_true = np.linalg.norm(truth[:, None] - truth[None], axis=2)
    d_got = np.linalg.norm(got[:, None] - got[None], axis=2)
    assert np.max(np.abs(d_true - d_got)) < 3e-4                        # measured 0.13 mm


@pytest.mark.parametrize("sense", [1.0, -1.0])
def test_axis_and_sense_from_the_markers(views, sense):
    # sense -1: the same images reported as clockwise angles; the fit must say the steps turn clockwise.
    reported = [(n, sense * a, d) for n, a, d in views]
    res = markers_axis(reported, CAMERA, size_m=0.03)
    assert res.sense == sense
    axis = res.axis
    # Measured: direction 0.010 deg, axis point 0.15 mm, residual 0.066 mm, angles 0.023 deg rms.
    assert np.rad2deg(np.arccos(np.clip(axis.direction @ CAMERA_FROM_BASE[:3, 2], -1, 1))) < 0.05
    offset = axis.point - CAMERA_FROM_BASE[:3, 3]                # the axis point on the platform
    assert np.linalg.norm(offset) < 4e-4
    q = res.quality()
    assert q["residual_rms_mm"] < 0.15 and q["views_used"] == 5
    assert q["angle_error_rms_deg"] < 0.05 and q["platform_normal_angle_deg"] < 0.05
    # Corners of views half a turn apart coincide in the turntable frame.
    corners = [corners_in_turntable(d, res.layout, CAMERA, axis.camera_from_base, res.sense * a)
               for _, a, d in reported]
    check = corner_agreement(corners, pairs_apart([a for _, a, _ in views], 180.0))
    assert check["pairs"] == 3 and check["median_mm"] < 0.2             # measured 0.10 mm


def test_a_misprinted_marker_size_is_measured_by_points_on_the_platform():
    true_size = 0.0294                                           # printed at 98%
    views = [(f"v{k}", a, detect_markers(_render(a, size_m=true_size, seed=10 + k))) for k, a in enumerate(ANGLES)]
    nominal = markers_axis(views, CAMERA, size_m=0.03)
    # Points another sensor measured on the platform (camera frame): they lie on the true platform plane.
    rng = np.random.default_rng(1)
    on_platform = np.column_stack([rng.uniform(-0.08, 0.08, (200, 2)), np.zeros(200)])
    points = frames.apply(CAMERA_FROM_BASE, on_platform) + rng.normal(0, 2e-4, (200, 3))
    s = plane_scale(nominal.axis.camera_from_base, points)
    assert abs(s - true_size / 0.03) < 0.002                             # measured 0.9807 for 0.98
    corrected = markers_axis(views, CAMERA, size_m=0.03 * s, sense=nominal.sense)
    assert np.linalg.norm(corrected.axis.point - CAMERA_FROM_BASE[:3, 3]) < 1.2e-3     # measured 0.61 mm
    assert np.linalg.norm(nominal.axis.point - CAMERA_FROM_BASE[:3, 3]) > 6e-3    # 8.9 mm: 2% of 0.42 m


def test_an_axis_in_the_wrong_place_shows_half_a_turn_later(views):
    res = markers_axis(views, CAMERA, size_m=0.03)
    moved = res.axis.camera_from_base @ frames.make_transform(np.eye(3), [0.001, 0.0, 0.0])     # 1 mm off
    corners = [corners_in_turntable(d, res.layout, CAMERA, moved, a) for _, a, d in views]
    check = corner_agreement(corners, pairs_apart(ANGLES, 180.0))
    assert 1.8 < check["median_mm"] < 2.2                                # twice the offset (2.00 measured)
    assert check["vertical_mad_mm"] < 0.05


def test_bad_marker_input_is_a_clear_error():
    with pytest.raises(ScannerError, match="unknown ArUco dictionary"):
        detect_markers(np.zeros((10, 10), np.uint8), "DICT_NOPE")
    blank = [(f"v{k}", a, {}) for k, a in enumerate(ANGLES)]
    with pytest.raises(ScannerError, match="platform marker"):
        markers_axis(blank, CAMERA, size_m=0.03)
    with pytest.raises(ScannerError, match="10 or more"):
        plane_scale(CAMERA_FROM_BASE, np.zeros((3, 3)))
