"""The second camera of a stereo sim rig: same world, pose and E/F as the stereo truth says."""

from __future__ import annotations

import numpy as np

from calibration import frames
from tests.sim.helpers import WHITE, capture


def test_stereo_rig_has_a_right_camera_and_a_true_stereo_calibration(make_rig):
    rig = make_rig(stereo=True)
    assert set(rig.cameras) == {"right"} and rig.cameras["right"] in rig.devices()
    stereo = rig.calibration.stereo
    assert stereo is not None and stereo.right.shape == rig.calibration.camera.shape
    cfg = rig.ground_truth._world.config
    assert abs(np.linalg.norm(stereo.right_from_camera[:3, 3]) - cfg.stereo_baseline_m) < 1e-12
    assert stereo.right_from_camera[0, 3] < 0, "the second camera is to the main camera's right"
    assert make_rig().calibration.stereo is None and make_rig().cameras == {}


def test_a_point_seen_by_both_cameras_projects_where_right_from_camera_says(make_rig):
    rig = make_rig(stereo=True)
    gt = rig.ground_truth
    with rig:
        left_img = capture(rig, WHITE).image
        right_img = rig.cameras["right"].capture().image
        pts_l = gt.points_camera()
        pts_r = gt.for_camera("right").points_camera()
        stereo = gt.calibration().stereo
    assert right_img.shape == left_img.shape and not np.array_equal(right_img, left_img)
    sel = np.isfinite(pts_l[..., 0])
    p_l = pts_l[sel][::7]
    p_r = frames.apply(stereo.right_from_camera, p_l)
    uv, _ = stereo.right.project(p_r)
    col, row = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    ok = (col >= 0) & (col < stereo.right.width) & (row >= 0) & (row < stereo.right.height)
    seen = pts_r[row[ok], col[ok]]
    footprint = p_r[ok, 2] / stereo.right.K[0, 0]          # metres per pixel at the point
    dist = np.linalg.norm(seen - p_r[ok], axis=1) / footprint
    # The right camera's own truth at the nearest pixel is the same surface point (within the rounding
    # to a pixel centre), except where the point is hidden from the right camera.
    assert ok.mean() > 0.95
    assert np.nanmedian(dist) < 0.8 and np.mean(dist < 1.5) > 0.85
    # Epipolar constraint with the true F: x_r^T F x_l = 0 (distance to the epipolar line ~ 0 px).
    uv_l, _ = gt.calibration().camera.project(p_l[ok])
    xl = np.column_stack([uv_l, np.ones(len(uv_l))])
    # F relates undistorted pixels; undistort both sides with the true models.
    nl = gt.calibration().camera.undistort_pixels(uv_l)
    nr = stereo.right.undistort_pixels(uv[ok])
    kl, kr = gt.calibration().camera.K, stereo.right.K
    xl = np.column_stack([nl, np.ones(len(nl))]) @ kl.T
    xr = np.column_stack([nr, np.ones(len(nr))]) @ kr.T
    lines = xl @ stereo.F.T
    d = np.abs(np.einsum("ij,ij->i", xr, lines)) / np.linalg.norm(lines[:, :2], axis=1)
    assert d.max() < 1e-6


def test_stereo_option_from_a_command_line_string(make_rig):
    assert "right" in make_rig(stereo="true").cameras
    assert make_rig(stereo="false").cameras == {}
