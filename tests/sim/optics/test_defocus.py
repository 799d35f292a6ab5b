"""Thin-lens defocus, blur that varies across the image, and the asymmetric point spread."""

from __future__ import annotations

import numpy as np
import pytest

from sim.optics.defocus import BlurLevels, Coma, coc_sigma_px


def test_circle_of_confusion_is_zero_at_focus_and_grows_with_the_inverse_distance():
    kw = {"focal_px": 1758.0, "aperture_m": 8e-3 / 2.8, "focus_m": 0.75}
    s = coc_sigma_px(np.array([0.75, 0.58, 0.92]), **kw)
    assert s[0] == pytest.approx(0.0, abs=1e-12)
    assert s[1] == pytest.approx(kw["aperture_m"] * 1758.0 * (1 / 0.58 - 1 / 0.75) / 4)     # ~0.49 px
    assert s[1] > s[2] > 0, "nearer than focus blurs more than as far beyond it"
    assert coc_sigma_px(0.75, **kw, base_sigma_px=0.5) == pytest.approx(0.5)


def _variance(image):
    ys, xs = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
    w = image / image.sum()
    mx = (w * xs).sum()
    return float((w * (xs - mx) ** 2).sum())


@pytest.mark.parametrize("sigma", [0.8, 1.1, 1.5])
def test_blended_levels_have_each_pixels_variance(sigma):
    levels = BlurLevels.mix(np.array([0.7, 1.2, 1.7]), np.full((41, 41), sigma))
    point = np.zeros((41, 41), np.float32)
    point[20, 20] = 1.0
    assert _variance(levels.apply(point)) == pytest.approx(sigma**2, rel=0.03)


def test_levels_follow_a_sigma_map():
    sigma = np.where(np.arange(64)[None, :] < 32, 0.6, 2.0).repeat(16, axis=0)
    levels = BlurLevels.for_sigmas(sigma)
    assert levels.sigmas_px[0] == pytest.approx(0.6) and levels.sigmas_px[-1] == pytest.approx(2.0)
    np.testing.assert_allclose(levels.weights.sum(axis=0), 1.0, atol=1e-6)
    image = np.zeros((16, 64), np.float32)
    image[:, ::8] = 1.0
    out = levels.apply(image)
    assert out[:, 8].max() > out[:, 40].max() * 1.5, "the sharp half keeps its lines"


def test_coma_grows_across_the_field_and_points_away_from_the_centre():
    shape, centre = (101, 101), (50.0, 50.0)
    coma = Coma(shape, centre, 0.2, 2.0)
    ys, xs = np.mgrid[0:101, 0:101]
    for x0, y0 in ((50, 50), (90, 50), (50, 10), (85, 85)):
        point = np.zeros(shape, np.float32)
        point[y0, x0] = 1.0
        out = coma.apply(point)
        rho = np.hypot(x0 - 50, y0 - 50) / np.hypot(50, 50)
        assert out.sum() == pytest.approx(1.0, rel=0.02)
        shift = np.array([(out * xs).sum() / out.sum() - x0, (out * ys).sum() / out.sum() - y0])
        expected = 0.2 * 2.0 * rho**2 * np.array([x0 - 50, y0 - 50]) / max(np.hypot(x0 - 50, y0 - 50), 1e-9)
        np.testing.assert_allclose(shift, expected, rtol=0.2, atol=0.01)   # to first order in the tail
    assert Coma(shape, centre, 0.0, 2.0).apply(point) is point
