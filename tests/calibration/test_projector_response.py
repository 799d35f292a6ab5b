"""The projector's response from camera frames of grey levels, through a gamma-encoding camera."""

import numpy as np
import pytest

from calibration.errors import ScannerError
from calibration.projector_response import (
    compensate,
    fit_camera_gamma,
    fit_projector_response,
    linearising_lut,
)

SHAPE = (60, 80)
LEVELS = [0, 16, 32, 64, 96, 128, 160, 192, 224, 255]


def _scene(seed=0):
    rng = np.random.default_rng(seed)
    albedo = rng.uniform(0.4, 0.9, SHAPE)
    falloff = np.linspace(0.7, 1.0, SHAPE[1])[None, :] * np.ones(SHAPE)
    return albedo * falloff


def _frame(linear, camera_gamma, rng, noise=0.002):
    lin = np.clip(linear + rng.normal(0, noise, linear.shape), 0, 1)
    return np.round(255 * lin ** camera_gamma).astype(np.uint8)


def _grey_ramp(projector_gamma, camera_gamma, *, ambient=0.03, seed=0):
    rng = np.random.default_rng(seed)
    scene = _scene(seed) * 0.8
    return [_frame(scene * (ambient + (v / 255) ** projector_gamma), camera_gamma, rng) for v in LEVELS]


@pytest.mark.parametrize("projector_gamma", [1.0, 2.2])
def test_gamma_through_a_gamma_encoding_camera(projector_gamma):
    camera_gamma = 1 / 2.2
    rng = np.random.default_rng(1)
    exposures = [0.004, 0.008, 0.016, 0.032]
    scene = _scene(1) * 0.8
    bracket = [_frame(scene * t / 0.032, camera_gamma, rng) for t in exposures]
    g = fit_camera_gamma(exposures, bracket)
    assert g == pytest.approx(camera_gamma, abs=0.02)
    res = fit_projector_response(LEVELS, _grey_ramp(projector_gamma, camera_gamma), camera_gamma=g)
    assert res.gamma == pytest.approx(projector_gamma, abs=0.05)
    assert res.response.shape == (256,) and res.response[0] == 0 and res.response[-1] == pytest.approx(1.0)
    assert np.all(np.diff(res.response) >= 0)
    truth = (np.arange(256) / 255) ** projector_gamma
    assert np.abs(res.response - truth).max() < 0.03


def test_ignoring_the_camera_response_gives_the_wrong_gamma():
    # A check that the test can fail: the same frames read as if the camera were linear.
    res = fit_projector_response(LEVELS, _grey_ramp(2.2, 1 / 2.2), camera_gamma=1.0)
    assert abs(res.gamma - 2.2) > 0.5


def test_pre_distorted_patterns_come_out_linear():
    gamma = 2.2
    ramp = np.arange(256, dtype=np.uint8)
    for sent in (compensate(ramp, gamma), linearising_lut((np.arange(256) / 255.0) ** gamma)[ramp]):
        light = (sent / 255.0) ** gamma
        assert np.abs(light - ramp / 255.0).max() < 0.02
    assert compensate(np.array([0.0, 0.5, 1.0]), 1.0).tolist() == [0, 128, 255]


def test_missing_levels_and_unlit_surfaces_are_clear_errors():
    frames = _grey_ramp(2.2, 1.0)
    with pytest.raises(ScannerError, match="levels 0 and 255"):
        fit_projector_response(LEVELS[1:], frames[1:])
    dark = [np.zeros(SHAPE, np.uint8) for _ in LEVELS]
    with pytest.raises(ScannerError, match="lit by the projector"):
        fit_projector_response(LEVELS, dark)
    with pytest.raises(ScannerError, match="3 or more exposures"):
        fit_camera_gamma([0.01, 0.02], frames[:2])
    with pytest.raises(ScannerError, match="256 non-decreasing"):
        linearising_lut(np.linspace(1, 0, 256))
