"""Each realism effect of the rig design alone: what it does to the frames is what its model says."""

from __future__ import annotations

import numpy as np
import pytest

from sim.profiles import PROFILES
from sim.render.sensor import fixed_patterns
from tests.sim.helpers import BLACK, WHITE, capture, linear

# One frame per effect at 96 pixels: each must change the ideal frame (and only the realism path runs).
# (The projector's response, leak, flare, timing and the sensor's patterns have their own tests below.)
EFFECTS = {
    "camera_f_number": 2.0, "projector_f_number": 2.0, "camera_psf_asymmetry": 0.3, "projector_psf_asymmetry": 0.3,
    "camera_k4": 20.0, "projector_principal_y": 0.95, "turntable_wobble_deg": 0.2,
}


def _stripes(half_period=8):
    image = np.zeros((768, 1024), np.uint8)
    image[:, (np.arange(1024) // half_period) % 2 == 0] = 255
    return image


def test_every_effect_is_a_parameter_of_the_rig_and_changes_the_frames(make_rig):
    def frame(**options):
        rig = make_rig(camera_width=96, seed=1, **options)
        with rig:
            rig.turntable.set_motor(True)
            rig.turntable.rotate_to(40.0)
            return capture(rig, _stripes()).image.astype(int)
    ideal = frame()
    for name, value in EFFECTS.items():
        assert np.abs(frame(**{name: value}) - ideal).sum() > 200, name
    assert set(PROFILES["realistic"]) <= set(PROFILES["harsh"]) | {"camera_focal_mm"}


def _lit_object_pixels(rig):
    xy, lit = rig.ground_truth.projector_coordinates()
    return lit & rig.ground_truth.object_mask()


def test_black_level_and_flare_lift_the_dark(make_rig):
    out = {}
    for name, options in (("ideal", {}), ("leak", {"projector_black_level": 0.02}),
                          ("flare", {"projector_flare": 0.05})):
        rig = make_rig(camera_width=160, ambient=0.0, read_noise_e=0.0, **options)
        with rig:
            out[name] = tuple(linear(capture(rig, p).image, rig) for p in (WHITE, BLACK, _stripes(32)))
            sel = _lit_object_pixels(rig)
            x = rig.ground_truth.projector_coordinates()[0][..., 0]
    dark = sel & (np.mod(x, 64) > 42) & (np.mod(x, 64) < 54)         # inside the black stripes
    white, black, stripes = out["ideal"]
    assert np.median(black[sel]) < 0.002 and np.median(stripes[dark] / white[dark]) < 0.01
    _, leak, _ = out["leak"]
    assert np.median(leak[sel] / white[sel]) == pytest.approx(0.02, rel=0.25)
    # Flare spreads the image's mean light: none for an all-black image, flare * 0.5 / (1 + flare) under
    # stripes of half white.
    _, flare_black, flare_stripes = out["flare"]
    assert np.median(flare_black[sel]) < 0.002
    assert np.median(flare_stripes[dark] / white[dark]) == pytest.approx(0.05 * 0.5 / 1.05, rel=0.3)


def test_srgb_response_and_channel_gains(make_rig):
    grey = np.full((768, 1024), 128, np.uint8)
    rig = make_rig(camera_width=96, ambient=0.0, projector_response="srgb", projector_gamma=2.4,
                   projector_channel_gain=(1.0, 0.8, 0.6))
    with rig:
        sel = _lit_object_pixels(rig)
        w, g = (linear(capture(rig, p).image, rig) for p in (WHITE, grey))
        rgb = linear(capture(rig, np.stack([WHITE] * 3, axis=-1)).image, rig)
    assert np.median(g[sel] / w[sel]) == pytest.approx(((128 / 255 + 0.055) / 1.055) ** 2.4, rel=0.05)
    ratios = [np.median(rgb[..., c][sel] / rgb[..., 0][sel]) for c in (1, 2)]
    assert ratios == pytest.approx([0.8, 0.6], rel=0.05)


def test_sensor_patterns_have_their_statistics_and_stay_fixed(make_rig):
    rig = make_rig(camera_width=160, camera_vignetting=0.3, camera_prnu=0.01, camera_dsnu_e=5.0)
    cfg, cam = rig.ground_truth._world.config, rig.ground_truth._renderer.camera
    gain, offset = fixed_patterns(cfg, cam, seed=0, stream=1)
    corners = gain[[0, 0, -1, -1], [0, -1, 0, -1]]
    assert corners.min() == pytest.approx(0.7, abs=0.03) and gain[64, 80] == pytest.approx(1.0, abs=0.03)
    rough = gain / fixed_patterns(cfg.__class__(**{**cfg.__dict__, "camera_prnu": 0.0}), cam, seed=0, stream=1)[0]
    assert np.std(rough) == pytest.approx(0.01, rel=0.1)
    assert np.std(offset) == pytest.approx(5.0 * np.sqrt(1 + 1 / 9), rel=0.1)
    again = fixed_patterns(cfg, cam, seed=0, stream=1)
    assert np.array_equal(gain, again[0]) and np.array_equal(offset, again[1])


def test_a_late_projector_shows_the_previous_image_first(make_rig):
    rig = make_rig(camera_width=96, projector_blocking=False, projector_latency_s=0.03, projector_jitter_s=0.0,
                   camera_shutter="global")
    with rig:
        sel = _lit_object_pixels(rig)
        rig.projector.show(BLACK)
        for _ in range(2):
            rig.camera.capture()
        rig.projector.show(WHITE)
        early, late = (linear(rig.camera.capture().image, rig) for _ in range(2))
    # Exposure 20 ms from 2 ms after show(): white from 30 ms on, so the first frame is still black.
    assert np.median(early[sel]) < 0.05 and np.median(late[sel]) > 0.3


def test_a_rolling_shutter_splits_a_change_by_rows(make_rig):
    rows = {}
    for shutter in ("global", "rolling"):
        rig = make_rig(camera_width=160, projector_blocking=False, projector_latency_s=0.02,
                       projector_jitter_s=0.0, camera_shutter=shutter, ambient=0.0)
        with rig:
            rig.projector.show(BLACK)
            for _ in range(2):
                rig.camera.capture()
            rig.projector.show(WHITE)
            frame = linear(rig.camera.capture().image, rig)
            settled = linear(rig.camera.capture().image, rig)
            sel = rig.ground_truth.projector_coordinates()[1]
        ratio = np.where(sel, frame / np.maximum(settled, 1e-6), np.nan)
        ys = np.nonzero(sel.any(axis=1))[0]
        rows[shutter] = (np.nanmedian(ratio[ys[: len(ys) // 5]]), np.nanmedian(ratio[ys[-len(ys) // 5:]]))
    # Exposures of 20 ms from 2 ms after show(), the image on at 20 ms: a global shutter sees 10% of it in
    # every row; rolling rows start 30 ms / H apart, so the lower rows see much more of it than the upper.
    assert rows["global"][0] == pytest.approx(0.1, abs=0.04) and rows["global"][1] == pytest.approx(0.1, abs=0.04)
    top, bottom = rows["rolling"]
    assert bottom > top + 0.25 and bottom > 0.8
