"""Pixel rays shared by models with the same parameters (a batch worker opens a session's calibration
once per view task), and recomputed for a model whose parameters differ."""

from __future__ import annotations

import numpy as np

from calibration import camera_model
from calibration.camera_model import CameraModel


def _model(fx: float = 300.0, k1: float = -0.1) -> CameraModel:
    return CameraModel(64, 48, np.array([[fx, 0, 31.5], [0, fx, 23.5], [0, 0, 1]]), np.array([k1, 0.02, 0, 0, 0]))


def test_same_parameters_share_the_rays_other_parameters_do_not():
    a, b = _model(), _model()
    rays = a.pixel_rays()
    assert b.pixel_rays() is rays and not rays.flags.writeable
    other = _model(fx=301.0).pixel_rays()
    assert other is not rays and not np.allclose(other, rays)
    # What the cache returns is what the model computes itself.
    n = a.undistort_pixels(np.stack(np.meshgrid(np.arange(64.0), np.arange(48.0)), -1))
    np.testing.assert_array_equal(rays[..., :2], n.astype(np.float32))
    np.testing.assert_array_equal(rays[..., 2], 1.0)


def test_the_cache_keeps_a_few_models_only():
    for i in range(camera_model._RAYS_CACHE_ENTRIES + 3):
        _model(fx=200.0 + i).pixel_rays()
    assert len(camera_model._RAYS_BY_PARAMETERS) == camera_model._RAYS_CACHE_ENTRIES
