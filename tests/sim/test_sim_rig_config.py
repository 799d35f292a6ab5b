"""The default rig geometry is a sensible desktop scanner, and scaled variants keep the optics."""

from __future__ import annotations

import numpy as np
import pytest

from calibration import frames
from sim.rig_config import SimRigConfig


def _working_volume(cfg, n=181):
    a = np.linspace(0, 2 * np.pi, n)
    ring = np.stack([cfg.working_radius_m * np.cos(a), cfg.working_radius_m * np.sin(a)], axis=1)
    return np.concatenate([np.column_stack([ring, np.full(n, z)])
                           for z in np.linspace(0, cfg.working_height_m, 14)])


def test_working_volume_fills_the_camera_and_fits_the_projector():
    cfg = SimRigConfig()
    pts = _working_volume(cfg)
    cam, proj = cfg.camera_model(), cfg.projector_model()
    uv, z = cam.project(frames.apply(cfg.camera_from_base(), pts))
    assert (z > 0).all() and (uv >= 0).all() and (uv[:, 0] < cam.width).all() and (uv[:, 1] < cam.height).all()
    assert np.ptp(uv[:, 1]) > 0.85 * cam.height
    projector_from_base = frames.invert(cfg.camera_from_projector()) @ cfg.camera_from_base()
    uv, z = proj.project(frames.apply(projector_from_base, pts))
    assert (z > 0).all() and (uv.min(axis=0) > 0.05 * np.array(proj.shape[::-1])).all()
    assert (uv.max(axis=0) < 0.95 * np.array(proj.shape[::-1])).all()


def test_views_are_upright_and_triangulate_at_about_20_degrees():
    cfg = SimRigConfig()
    cam = cfg.camera_model()
    low, high = cam.project(frames.apply(cfg.camera_from_base(), [[0, 0, 0.0], [0, 0, 0.2]]))[0]
    assert high[1] < low[1], "up on the axis is up in the image"
    cfp = cfg.camera_from_projector()
    assert np.linalg.norm(cfp[:3, 3]) == pytest.approx(cfg.baseline_m)
    assert cfp[0, 3] > 0, "projector to the camera's right"
    assert 18 < frames.rotation_angle_deg(cfp) < 25
    eye = frames.invert(cfg.camera_from_base())[:3, 3]
    assert np.degrees(np.arctan2(eye[2] - cfg.target_height_m, np.hypot(*eye[:2]))) == pytest.approx(cfg.camera_elevation_deg)


def test_scaled_config_has_the_same_optics():
    cfg = SimRigConfig()
    small = cfg.scaled(320)
    big_model, small_model = cfg.camera_model(), small.camera_model()
    assert small_model.shape == (256, 320)
    pts = _working_volume(cfg)
    uv_big, _ = big_model.project(frames.apply(cfg.camera_from_base(), pts))
    uv_small, _ = small_model.project(frames.apply(small.camera_from_base(), pts))
    np.testing.assert_allclose(uv_small, (uv_big + 0.5) * 0.25 - 0.5, atol=1e-9)
    cal = small.true_calibration()
    assert cal.source == "simulated-truth" and cal.camera.width == 320
    np.testing.assert_allclose(cal.camera_from_projector, cfg.camera_from_projector())


def test_invalid_config_values_are_rejected():
    with pytest.raises(ValueError, match="bit_depth"):
        SimRigConfig(bit_depth=20)
    with pytest.raises(ValueError, match="full_well_e"):
        SimRigConfig(full_well_e=0)
