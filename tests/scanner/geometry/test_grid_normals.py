"""Grid normals of a synthesised sphere match the analytic ones; discontinuities are not bridged."""

import numpy as np

from calibration.camera_model import CameraModel
from scanner.geometry.grid_normals import grid_normals


def test_sphere_normals_and_incidence():
    cam = CameraModel(160, 120, [[150, 0, 80], [0, 150, 60], [0, 0, 1]])
    rays = cam.pixel_rays().astype(np.float64)
    d = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    centre, radius = np.array([0.0, 0.0, 0.5]), 0.1
    b = d @ centre
    disc = b**2 - (centre @ centre - radius**2)
    hit = disc > 0
    t = np.where(hit, b - np.sqrt(np.where(hit, disc, 0)), np.nan)
    points = d * t[..., None]
    normals, defined, incidence = grid_normals(points.astype(np.float32), hit)
    truth = (points - centre) / radius
    inner = defined & (np.einsum("hwc,hwc->hw", np.nan_to_num(truth), -d) > 0.3)
    assert inner.sum() > 0.5 * hit.sum()
    dots = np.einsum("hwc,hwc->hw", normals, np.nan_to_num(truth))[inner]
    assert np.percentile(dots, 5) > 0.999
    cos_true = np.einsum("hwc,hwc->hw", np.nan_to_num(truth), -d)[inner]
    angle_err = np.degrees(np.abs(np.arccos(np.clip(incidence[inner], 0, 1)) - np.arccos(np.clip(cos_true, 0, 1))))
    assert np.median(angle_err) < 0.5 and angle_err.max() < 3.0
    assert not defined[~hit].any() and np.all(normals[~hit] == 0)


def test_depth_jump_is_not_bridged():
    cam = CameraModel(40, 30, [[40, 0, 20], [0, 40, 15], [0, 0, 1]])
    rays = cam.pixel_rays().astype(np.float64)
    depth = np.where(np.arange(40)[None, :] < 20, 0.5, 0.8)      # two fronto-parallel planes
    points = (rays * depth[..., None]).astype(np.float32)
    normals, defined, _ = grid_normals(points, np.ones((30, 40), bool))
    # Pixels next to the jump use their own side only: normals stay facing the camera.
    assert np.all(normals[defined][:, 2] < -0.999)
    assert defined[:, 19].all() and defined[:, 20].all()
