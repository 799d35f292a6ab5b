"""The simulator's own lens: rays invert projection; OpenCV's five coefficients fit it only approximately."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.camera_model import CameraModel
from sim.optics.lens import LensDistortion, SimLens
from sim.profiles import profile_config
from sim.rig_config import SimRigConfig


def _lens(distortion: LensDistortion, width=320, height=256) -> SimLens:
    model = CameraModel.from_fov(width, height, hfov_deg=40.0)
    model.K[0, 2] += 1.1
    return SimLens(width, height, model.K, distortion)


REALISTIC = LensDistortion((-0.05, 0.03, -0.05, 0.3), (4e-4, -3e-4, 1.5), (4e-4, 1e-3, -3e-4, -1e-3))


def test_pixel_rays_project_back_onto_their_pixels():
    lens = _lens(REALISTIC)
    rays = lens.pixel_rays().reshape(-1, 3).astype(np.float64)
    ys, xs = np.mgrid[0 : lens.height, 0 : lens.width]
    back, _ = lens.project(rays * 0.7)
    assert np.abs(back - np.stack([xs.ravel(), ys.ravel()], axis=1)).max() < 1e-3    # float32 rays
    xy = lens.undistort_pixels(np.array([[3.0, 250.0], [160.2, 128.7]]))
    np.testing.assert_allclose(lens.project(np.column_stack([xy, np.ones(2)]))[0], [[3.0, 250.0], [160.2, 128.7]],
                               atol=1e-9)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-0.4, 0.4, 50), rng.uniform(-0.3, 0.3, 50)
    analytic = REALISTIC.jacobian(x, y)
    h = 1e-7
    for got, (dx, dy, k) in zip(analytic, [(h, 0, 0), (0, h, 0), (h, 0, 1), (0, h, 1)]):
        numeric = (REALISTIC.distort(x + dx, y + dy)[k] - REALISTIC.distort(x - dx, y - dy)[k]) / (2 * h)
        np.testing.assert_allclose(got, numeric, atol=1e-6)


def test_opencv_model_fits_a_lens_inside_its_family_exactly_and_this_one_only_approximately():
    inside = _lens(LensDistortion((-0.05, 0.02, 0.0, 0.0), (4e-4, -3e-4, 0.0)))
    assert inside.fit().rms_px < 1e-6
    np.testing.assert_allclose(inside.fitted_model().dist, [-0.05, 0.02, 4e-4, -3e-4, 0.0], atol=1e-7)
    fit = _lens(REALISTIC, 1280, 1024).fit()
    # Measured: 0.039 px RMS, 0.17 px at worst over the 1280-pixel image; a field, not noise.
    assert 0.02 < fit.rms_px < 0.08 and 0.08 < fit.max_px < 0.35
    summary = fit.summary()
    assert len(summary["field_px"]) == 4 and len(summary["field_px"][0]) == 5


def test_rig_lenses_by_profile():
    ideal = SimRigConfig()
    assert isinstance(ideal.camera_lens(), CameraModel) and ideal.camera_lens() is not None
    realistic = profile_config("realistic").scaled(320)
    lens = realistic.camera_lens()
    assert isinstance(lens, SimLens) and lens.shape == (256, 320)
    model = realistic.camera_model()           # what the true calibration reports: the best fit
    assert isinstance(model, CameraModel) and model.dist.size == 5 and model.rms_px > 0
    cal = realistic.true_calibration()
    assert cal.camera.K[0, 0] == pytest.approx(model.K[0, 0])
    assert isinstance(realistic.projector_lens(), SimLens)
    # The upward throw: the principal point near the bottom edge, and the image still centred on the target.
    proj = realistic.projector_model()
    assert proj.K[1, 2] == pytest.approx(0.95 * 768 - 0.5, abs=3.0)
