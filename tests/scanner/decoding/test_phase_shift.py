"""Phase-shift patterns decode back to the continuous projector coordinates that made them."""

import math

import cv2
import numpy as np
import pytest

from calibration.errors import ScannerError
from scanner.decoding.graycode import decode_gray_code
from scanner.decoding.phase_decode import PhaseDecodeOptions, decode_phase_shift, wrapped_phase
from scanner.decoding.phase_shift import phase_shift_sequence, temporal_periods

PROJ = (160, 120)


def _camera_view(seq, *, scale=1.6, offset=3.3, noise=1.0, blur=0.8, ambient=20.0, gain=0.9, seed=0,
                 projector_gamma=None, camera_gamma=None, gray_shift_px=0.0, albedo=None):
    """A camera seeing the projector magnified, with blur, albedo, ambient light, noise and responses.

    ``gray_shift_px`` displaces the Gray-code frames (only) along the projector
    x axis, as if their stripe edges were misplaced by blur or a bad threshold.
    Returns the frames and the true projector (x, y) of every camera pixel.
    """
    rng = np.random.default_rng(seed)
    h, w = int(seq.height * scale) - 8, int(seq.width * scale) - 8
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    map_x, map_y = (xs - offset) / scale, (ys - offset) / scale
    if albedo is None:
        albedo = 0.4 + 0.5 * rng.random((h, w)).astype(np.float32)
    frames = []
    for spec, img in zip(seq.specs, seq.images()):
        light = (img.astype(np.float32) / 255.0) ** (projector_gamma or 1.0)
        light = cv2.GaussianBlur(light, (0, 0), blur)
        mx = map_x + np.float32(gray_shift_px) if spec.kind == "gray" else map_x
        s = cv2.remap(light, mx, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        val = albedo * (gain * 255.0 * s + ambient)
        if camera_gamma is not None:
            val = 255.0 * (np.clip(val, 0, 255) / 255.0) ** camera_gamma
        val = val + rng.normal(0, noise, (h, w))
        frames.append(np.clip(np.rint(val), 0, 255).astype(np.uint8))
    return np.stack(frames), map_x, map_y


def _inside(map_x, map_y, margin=1.5):
    return (map_x > margin) & (map_x < PROJ[0] - 1 - margin) & (map_y > margin) & (map_y < PROJ[1] - 1 - margin)


def test_sequence_layout_and_patterns():
    seq = phase_shift_sequence(*PROJ, steps=4, period_px=16)
    kinds = [s.kind for s in seq.specs]
    assert kinds[:2] == ["white", "black"]
    # Per axis 4 phase steps and a Gray code of 8-pixel stripes (20 and 15 stripes: 5 and 4 bits), with inverses.
    assert kinds.count("phase") == 8 and kinds.count("gray") == 2 * (5 + 4)
    imgs = seq.images()
    for i, s in enumerate(seq.specs):
        if s.inverted:
            assert np.array_equal(imgs[i], 255 - imgs[i - 1])
    row = imgs[seq.index("col_p0_s0")][0].astype(float) / 255
    x = np.arange(PROJ[0])
    assert np.allclose(row, 0.5 + 0.5 * np.cos(2 * np.pi * (x + 0.5) / 16), atol=0.003)
    temporal = phase_shift_sequence(*PROJ, unwrapping="temporal", period_px=8, ratio=6)
    assert temporal.periods_px["col"][0] == 8 and temporal.periods_px["col"][-1] >= PROJ[0] + 8
    assert all(b / a <= 6 + 1e-9 for a, b in zip(temporal.periods_px["col"], temporal.periods_px["col"][1:]))
    assert not any(s.kind == "gray" for s in temporal.specs)


def test_gray_part_decodes_to_half_period_stripes():
    seq = phase_shift_sequence(*PROJ, period_px=8)
    imgs = seq.images()
    d = decode_gray_code([imgs[i] for i in seq.gray_frame_indices()], seq.gray_sequence())
    assert d.column_valid.all()
    assert np.array_equal(d.column[0], np.arange(PROJ[0]) // 4)
    assert np.array_equal(d.row[:, 0], np.arange(PROJ[1]) // 4)


@pytest.mark.parametrize("unwrapping", ["gray", "temporal"])
def test_patterns_themselves_decode_to_pixel_coordinates(unwrapping):
    seq = phase_shift_sequence(*PROJ, unwrapping=unwrapping)
    d = decode_phase_shift(seq.images(), seq, options=PhaseDecodeOptions(saturation_level=None))
    assert d.column_valid.all() and d.row_valid.all()
    assert np.abs(d.column - np.arange(PROJ[0])[None, :]).max() < 0.02     # 8-bit pattern quantisation
    assert np.abs(d.row - np.arange(PROJ[1])[:, None]).max() < 0.02


@pytest.mark.parametrize("unwrapping", ["gray", "temporal"])
def test_camera_view_recovers_projector_map_to_subpixel(unwrapping):
    seq = phase_shift_sequence(*PROJ, unwrapping=unwrapping)
    frames, map_x, map_y = _camera_view(seq)
    d = decode_phase_shift(frames, seq)
    inside = _inside(map_x, map_y)
    assert d.column_valid[inside].mean() > 0.99 and d.row_valid[inside].mean() > 0.99
    ex = np.abs(d.column - map_x)[inside & d.column_valid]
    ey = np.abs(d.row - map_y)[inside & d.row_valid]
    assert np.median(ex) < 0.05 and np.median(ey) < 0.05
    assert ex.max() < 0.5 and ey.max() < 0.5                 # no unwrapping error anywhere


def test_complementary_gray_unwrapping_has_no_jumps_at_period_edges():
    """Gray stripes misplaced by 1.5 projector pixels: plain Gray unwrapping jumps a period, ours does not."""
    period = 16
    seq = phase_shift_sequence(*PROJ, period_px=period, rows=False)
    frames, map_x, map_y = _camera_view(seq, gray_shift_px=1.5, noise=0.5)
    d = decode_phase_shift(frames, seq)
    inside = _inside(map_x, map_y, margin=3)
    err = np.abs(d.column - map_x)[inside & d.column_valid]
    assert d.column_valid[inside].mean() > 0.99
    assert err.max() < 0.5
    # The same frames unwrapped plainly (fringe order = stripe index // 2) jump by a period near the wraps.
    g = decode_gray_code([frames[i] for i in seq.gray_frame_indices()], seq.gray_sequence())
    plain = (d.column_phase / (2 * np.pi) + (g.column >> 1)) * period - 0.5
    plain_err = np.abs(plain - map_x)[inside & g.column_valid]
    near_wrap = ((map_x + 0.5) % period)[inside & g.column_valid]
    near_wrap = np.minimum(near_wrap, period - near_wrap) < 1.5
    assert (plain_err[near_wrap] > period / 2).mean() > 0.3
    assert (err > period / 2).sum() == 0


def test_temporal_unwrapping_has_no_jumps_and_rejects_inconsistent_levels():
    seq = phase_shift_sequence(*PROJ, unwrapping="temporal", period_px=8, rows=False)
    frames, map_x, map_y = _camera_view(seq, noise=1.0)
    d = decode_phase_shift(frames, seq)
    inside = _inside(map_x, map_y)
    err = np.abs(d.column - map_x)[inside & d.column_valid]
    assert d.column_valid[inside].mean() > 0.99 and err.max() < 0.5
    # Corrupt the coarse levels in a patch (as by a moving object) by half a fine period: those
    # pixels are rejected, not unwrapped wrongly.
    bad = frames.copy()
    for i, s in enumerate(seq.specs):
        if s.kind == "phase" and s.level > 0:
            bad[i, 40:60, 40:80] = np.roll(bad[i], 6, axis=1)[40:60, 40:80]    # 3.75 projector px
    d2 = decode_phase_shift(bad, seq)
    patch = np.zeros_like(inside)
    patch[40:60, 40:80] = True
    assert d2.column_valid[patch].mean() < 0.5
    err2 = np.abs(d2.column - map_x)[patch & d2.column_valid]
    assert (err2 > 1).sum() == 0


@pytest.mark.parametrize("unwrapping", ["gray", "temporal"])
def test_noise_robustness_and_error_estimate(unwrapping):
    seq = phase_shift_sequence(*PROJ, unwrapping=unwrapping)
    frames, map_x, map_y = _camera_view(seq, noise=5.0, seed=3)
    d = decode_phase_shift(frames, seq, options=PhaseDecodeOptions(noise_grey=5.0))
    inside = _inside(map_x, map_y, margin=3)
    ok = inside & d.column_valid
    err = np.abs(d.column - map_x)[ok]
    assert ok.sum() > 0.95 * inside.sum()
    assert np.median(err) < 0.15 and (err > 1).mean() < 0.002
    # The modulation-based sigma predicts the actual scatter within a factor of two.
    rms = float(np.sqrt(np.mean(err ** 2)))
    predicted = float(np.sqrt(np.mean(d.column_sigma_px[ok] ** 2)))
    assert 0.5 < rms / predicted < 2.0


def test_modulation_confidence_flags_low_contrast_and_shadow():
    seq = phase_shift_sequence(*PROJ, rows=False)
    frames, map_x, map_y = _camera_view(seq)
    frames = frames.copy()
    # Low contrast (as from subsurface scattering): the sinusoids lose 70% of their swing there.
    sub = (slice(30, 60), slice(30, 70))
    for i, s in enumerate(seq.specs):
        if s.kind == "phase":
            f = frames[i].astype(np.float32)
            mean = frames[[j for j, t in enumerate(seq.specs) if t.kind == "phase"]].astype(np.float32).mean(0)
            frames[i][sub] = np.clip(mean[sub] + 0.3 * (f[sub] - mean[sub]), 0, 255).astype(np.uint8)
    # Shadow: no projector light at all.
    frames[:, 100:130, 100:150] = 12
    d = decode_phase_shift(frames, seq)
    assert np.median(d.column_confidence[sub]) < 0.6 * np.median(d.column_confidence[_inside(map_x, map_y)])
    assert not d.lit[100:130, 100:150].any() and not d.column_valid[100:130, 100:150].any()
    # Below the modulation fraction the pixels are rejected.
    strict = decode_phase_shift(frames, seq, options=PhaseDecodeOptions(min_modulation_fraction=0.5))
    assert strict.column_valid[sub].mean() < 0.05 and strict.column_valid[_inside(map_x, map_y)].mean() > 0.5


def test_saturated_pixels_are_rejected():
    seq = phase_shift_sequence(*PROJ, rows=False)
    h, w = int(PROJ[1] * 1.6) - 8, int(PROJ[0] * 1.6) - 8
    albedo = np.full((h, w), 0.6, np.float32)
    albedo[20:50, 20:60] = 1.6               # a highlight that clips the sinusoids' peaks
    frames, _, _ = _camera_view(seq, albedo=albedo)
    d = decode_phase_shift(frames, seq)
    assert d.saturated[22:48, 22:58].all() and not d.column_valid[22:48, 22:58].any()
    assert not d.saturated[60:, 70:].any() and d.column_valid[60:, 70:].mean() > 0.99
    kept = decode_phase_shift(frames, seq, options=PhaseDecodeOptions(saturation_level=None))
    assert kept.column_valid[22:48, 22:58].all()


def test_projector_gamma_is_predistorted():
    plain = phase_shift_sequence(*PROJ, steps=4, period_px=16, rows=False)
    pre = phase_shift_sequence(*PROJ, steps=4, period_px=16, rows=False, projector_gamma=2.2)
    errs = []
    for seq in (plain, pre):
        frames, map_x, map_y = _camera_view(seq, projector_gamma=2.2, noise=0.3, blur=0.3)
        d = decode_phase_shift(frames, seq)
        errs.append(np.median(np.abs(d.column - map_x)[_inside(map_x, map_y) & d.column_valid]))
    assert errs[1] < 0.4 * errs[0] and errs[1] < 0.03


def test_measured_projector_response_is_predistorted_like_its_gamma():
    curve = (np.arange(256) / 255.0) ** 2.2
    by_curve = phase_shift_sequence(*PROJ, rows=False, projector_response=curve)
    by_gamma = phase_shift_sequence(*PROJ, rows=False, projector_gamma=2.2)
    i = by_curve.index("col_p0_s3")
    diff = np.abs(by_curve.image(i).astype(int) - by_gamma.image(i).astype(int))
    assert diff.max() <= 3 and np.median(diff) <= 1
    with pytest.raises(ValueError, match="256"):
        phase_shift_sequence(*PROJ, projector_response=curve[:100])


def test_camera_gamma_is_linearised():
    seq = phase_shift_sequence(*PROJ, steps=4, period_px=16, rows=False)
    frames, map_x, map_y = _camera_view(seq, camera_gamma=1 / 2.2, noise=0.3, ambient=5, blur=0.3)
    inside = _inside(map_x, map_y)
    raw = decode_phase_shift(frames, seq)
    lin = decode_phase_shift(frames, seq, options=PhaseDecodeOptions(camera_gamma=1 / 2.2))
    e_raw = np.median(np.abs(raw.column - map_x)[inside & raw.column_valid])
    e_lin = np.median(np.abs(lin.column - map_x)[inside & lin.column_valid])
    assert e_lin < 0.5 * e_raw


def test_three_step_wrapped_phase():
    x = np.linspace(0, 4 * np.pi, 200, endpoint=False, dtype=np.float32)
    frames = [np.tile((100 + 80 * np.cos(x - 2 * np.pi * k / 3)).astype(np.uint8), (5, 1)) for k in range(3)]
    phase, mod = wrapped_phase(frames)
    err = np.angle(np.exp(1j * (phase[2] - x % (2 * np.pi))))
    assert np.abs(err).max() < 0.02 and np.allclose(mod, 80, atol=1.5)


def test_bad_inputs_are_rejected():
    seq = phase_shift_sequence(*PROJ, rows=False)
    imgs = seq.images()
    with pytest.raises(ScannerError, match="needs"):
        decode_phase_shift(imgs[:-1], seq)
    with pytest.raises(ScannerError, match="grey"):
        decode_phase_shift([np.dstack([i, i, i]) for i in imgs], seq)
    with pytest.raises(ScannerError, match="differ"):
        decode_phase_shift(imgs[:-1] + [imgs[-1][:-1]], seq)
    for kwargs in ({"steps": 2}, {"period_px": 7}, {"unwrapping": "spatial"}, {"ratio": 1.0}):
        with pytest.raises(ValueError):
            phase_shift_sequence(*PROJ, **kwargs)
    assert temporal_periods(100, 16, 4)[-1] == pytest.approx(116) and len(temporal_periods(100, 16, 4)) == 3
    assert math.isclose(temporal_periods(1024, 16, 12)[-1], 1040)
