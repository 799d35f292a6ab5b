"""The laser-stripe finder on synthetic stripes with known sub-pixel centres."""

from __future__ import annotations

import numpy as np
import pytest

from scanner.decoding.laser_stripe import StripeOptions, find_stripe, laser_signal

H, W = 120, 200


def _stripes(centres: np.ndarray, *, sigma_px: float = 1.2, amplitude: float = 0.6, noise: float = 0.01,
             seed: int = 0) -> np.ndarray:
    """Rows with a Gaussian stripe averaged over each pixel (exact, via the error function)."""
    from scipy.special import ndtr

    x = np.arange(W)[None, :]
    c = centres[:, None]
    lo, hi = (x - 0.5 - c) / sigma_px, (x + 0.5 - c) / sigma_px
    profile = (ndtr(hi) - ndtr(lo)) * sigma_px * np.sqrt(2 * np.pi)
    rng = np.random.default_rng(seed)
    return (amplitude * profile + noise * rng.standard_normal((len(centres), W))).astype(np.float32)


@pytest.mark.parametrize("method", ["centroid", "gaussian"])
def test_subpixel_centres_are_recovered(method):
    rng = np.random.default_rng(1)
    centres = rng.uniform(20, W - 20, H)
    stripe = find_stripe(_stripes(centres), options=StripeOptions(method=method))
    assert stripe.count == H
    err = stripe.columns - centres
    assert np.median(np.abs(err)) < 0.03
    assert np.max(np.abs(err)) < 0.12
    assert np.all(stripe.confidence > 0.5)


@pytest.mark.parametrize("method, limit_px", [("centroid", 0.08), ("gaussian", 0.01)])
def test_bias_is_small_across_the_pixel_phase(method, limit_px):
    # Centres sweeping one pixel in small steps: a systematic (phase-dependent) error would show here.
    # The centroid of a stripe this narrow (sigma 0.8 px) locks towards pixel centres by ~0.06 px.
    centres = 100.0 + np.linspace(0.0, 1.0, H, endpoint=False)
    stripe = find_stripe(_stripes(centres, noise=0.0, sigma_px=0.8), options=StripeOptions(method=method))
    assert np.max(np.abs(stripe.columns - centres)) < limit_px


def test_empty_rows_and_weak_rows_give_no_stripe():
    centres = np.full(H, 80.3)
    img = _stripes(centres)
    img[: H // 2] = 0.01 * np.random.default_rng(2).standard_normal((H // 2, W))
    stripe = find_stripe(img)
    assert not stripe.valid[: H // 2].any()
    assert stripe.valid[H // 2:].all()
    assert np.all(stripe.confidence[: H // 2] == 0)


def test_secondary_reflection_rejects_the_row_unless_masked_out():
    centres = np.full(H, 60.4)
    img = _stripes(centres)
    reflection = _stripes(np.full(H, 150.0), amplitude=0.45, noise=0.0)
    img[::2] += reflection[::2]                  # every other row has a strong second peak
    stripe = find_stripe(img)
    assert not stripe.valid[::2].any() and stripe.rejected[::2].all()
    assert np.allclose(stripe.columns[1::2], 60.4, atol=0.1)
    # The working-volume mask says the stripe cannot be beyond column 120: the rows come back.
    allowed = np.zeros((H, W), bool)
    allowed[:, :120] = True
    masked = find_stripe(img, allowed=allowed)
    assert masked.valid.all()
    assert np.allclose(masked.columns, 60.4, atol=0.1)


def test_weak_secondary_peak_is_tolerated():
    img = _stripes(np.full(H, 60.4)) + _stripes(np.full(H, 150.0), amplitude=0.15, noise=0.0)
    stripe = find_stripe(img)
    assert stripe.valid.all()
    assert np.allclose(stripe.columns, 60.4, atol=0.1)


def test_wide_glare_is_rejected():
    img = _stripes(np.full(H, 100.0), sigma_px=15.0, amplitude=0.2)
    stripe = find_stripe(img, options=StripeOptions(max_width_px=20))
    assert stripe.count == 0 and stripe.rejected.sum() > H // 2


def test_saturated_flat_top_stripe_centre():
    centres = np.full(H, 77.25)
    img = np.minimum(_stripes(centres, sigma_px=2.0, amplitude=2.0, noise=0.0), 1.0)
    for method in ("centroid", "gaussian"):
        stripe = find_stripe(img, options=StripeOptions(method=method))
        assert np.allclose(stripe.columns, 77.25, atol=0.05), method


def test_laser_signal_difference_and_top_hat():
    rng = np.random.default_rng(3)
    ramp = np.tile(np.linspace(20, 200, W), (H, 1))
    stripe = 255 * _stripes(np.full(H, 90.0), noise=0.0, amplitude=0.2)
    off = np.clip(ramp + rng.normal(0, 1, (H, W)), 0, 255).astype(np.uint8)
    on = np.clip(off.astype(float) + stripe, 0, 255).astype(np.uint8)
    diff = laser_signal(on, off)
    assert diff.dtype == np.float32 and abs(float(diff.max()) - stripe.max() / 255) < 0.01
    tophat = laser_signal(on)                     # no laser-off frame: the ramp must go
    assert np.median(np.abs(tophat[:, :60])) < 0.01
    # The opening under a sloped background is not symmetric about the ridge: ~0.1 px bias.
    assert np.allclose(find_stripe(tophat).columns, 90.0, atol=0.2)
    colour = np.zeros((H, W, 3), np.uint8)
    colour[..., 1] = on
    assert np.allclose(laser_signal(colour, channel=1), tophat)
