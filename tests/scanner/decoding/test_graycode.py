"""Gray-code patterns decode back to the projector coordinates that made them."""

import cv2
import numpy as np
import pytest

from calibration.errors import ScannerError
from scanner.decoding.graycode import GrayDecodeOptions, bits_for, decode_gray_code, gray_code_sequence
from scanner.decoding.stripe_subpixel import refine_stripes


def test_sequence_is_gray_code():
    seq = gray_code_sequence(100, 40)
    assert len(seq) == 2 + 2 * (bits_for(100) + bits_for(40))
    imgs = seq.images()
    # Each pattern's inverse is its complement.
    for i, s in enumerate(seq.specs):
        if s.inverted:
            assert np.array_equal(imgs[i], 255 - imgs[i - 1])
    # Adjacent columns differ in exactly one bit.
    cols = np.stack([imgs[i][0] > 0 for i, s in enumerate(seq.specs) if s.axis == "col" and not s.inverted])
    changes = (cols[:, 1:] != cols[:, :-1]).sum(axis=0)
    assert np.all(changes == 1)


def test_decode_patterns_back_to_indices():
    seq = gray_code_sequence(200, 120)
    d = decode_gray_code(seq.images(), seq)
    assert d.column_valid.all() and d.row_valid.all()
    assert np.array_equal(d.column, np.broadcast_to(np.arange(200), (120, 200)))
    assert np.array_equal(d.row, np.broadcast_to(np.arange(120)[:, None], (120, 200)))


def _camera_view(seq, *, scale=1.6, offset=3.3, albedo=None, ambient=20, noise=2.0, blur=0.8, seed=0):
    """A camera seeing the projector magnified along x and y, with blur, albedo, ambient and noise."""
    rng = np.random.default_rng(seed)
    h, w = int(seq.height * scale) - 8, int(seq.width * scale) - 8
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    map_x = (xs - offset) / scale
    map_y = (ys - offset) / scale
    if albedo is None:
        albedo = 0.3 + 0.6 * rng.random((h, w)).astype(np.float32)
    frames = []
    for img in seq.images():
        p = cv2.GaussianBlur(img.astype(np.float32), (0, 0), blur)
        s = cv2.remap(p, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        val = albedo * (0.9 * s + ambient) + rng.normal(0, noise, (h, w))
        frames.append(np.clip(val, 0, 255).astype(np.uint8))
    return np.stack(frames), map_x, map_y


def test_decode_camera_view_with_noise_and_albedo():
    seq = gray_code_sequence(128, 96)
    frames, map_x, map_y = _camera_view(seq)
    d = decode_gray_code(frames, seq)
    inside = (map_x > 1) & (map_x < 126) & (map_y > 1) & (map_y < 94)
    assert d.column_valid[inside].mean() > 0.8
    err = np.abs(d.column - map_x)[d.column_valid & inside]
    assert np.mean(err <= 1.0) > 0.995


def test_shadow_and_inconsistent_pixels_are_invalid():
    seq = gray_code_sequence(64, 32)
    frames = np.stack(seq.images()).copy()
    frames[:, :5, :5] = 10            # shadow: nothing changes
    frames[2:, 10:15, 10:15] = 240    # pattern and inverse both bright
    d = decode_gray_code(frames, seq)
    assert not d.column_valid[:5, :5].any() and not d.lit[:5, :5].any()
    assert not d.column_valid[10:15, 10:15].any()
    assert d.column_valid[20:, 20:].all()


def test_bad_frame_sets_are_rejected():
    seq = gray_code_sequence(64, 32)
    imgs = seq.images()
    with pytest.raises(ScannerError, match="needs"):
        decode_gray_code(imgs[:-1], seq)
    with pytest.raises(ScannerError, match="grey"):
        decode_gray_code([np.dstack([i, i, i]) for i in imgs], seq)
    with pytest.raises(ScannerError, match="differ"):
        decode_gray_code(imgs[:-1] + [imgs[-1][:-1]], seq)


def test_stripe_edges_give_subpixel_columns():
    seq = gray_code_sequence(128, 96)
    frames, map_x, map_y = _camera_view(seq, scale=2.3, offset=1.7, noise=1.0)
    d = decode_gray_code(frames, seq)
    px, refined = refine_stripes(d.column, d.column_valid, frames, seq, axis="col")
    py, _ = refine_stripes(d.row, d.row_valid, frames, seq, axis="row")
    inside = d.column_valid & (map_x > 2) & (map_x < 125)
    # Pixel-centre convention: projector column c covers [c - 0.5, c + 0.5].
    int_err = np.abs(d.column - map_x)[inside]
    sub_err = np.abs(px - map_x)[inside & refined]
    assert refined[inside].mean() > 0.8
    assert np.median(sub_err) < 0.1 < np.median(int_err)
    rows_ok = d.row_valid & (map_y > 2) & (map_y < 93)
    assert np.median(np.abs(py - map_y)[rows_ok]) < 0.1


def test_12_bit_frames_in_16_bit_images_decode_like_8_bit_ones():
    """A 12-bit sensor's frames (values up to 4095 in uint16) use thresholds scaled to 12 bits."""
    seq = gray_code_sequence(64, 16, rows=False)
    frames8 = np.stack([np.where(seq.image(i) > 0, 200, 20).astype(np.uint8)[:1].repeat(8, 0)
                        for i in range(len(seq))])
    frames12 = (frames8.astype(np.uint16) * 16)
    d8 = decode_gray_code(frames8, seq)
    d12 = decode_gray_code(frames12, seq)
    assert d8.column_valid.all()
    assert np.array_equal(d12.column_valid, d8.column_valid) and np.array_equal(d12.column, d8.column)


def test_a_sequence_without_rows_refines_columns_and_leaves_rows_unrefined():
    """rows = false: the row axis has no bits, so its (empty) bit table must still be (0, 2) for the kernel."""
    seq = gray_code_sequence(64, 32, rows=False)
    frames = np.stack(seq.images())
    d = decode_gray_code(frames, seq)
    px, refined = refine_stripes(d.column, d.column_valid, frames, seq, axis="col")
    assert refined.any() and np.isfinite(px[d.column_valid]).all()
    py, refined_rows = refine_stripes(np.zeros_like(d.column), np.zeros_like(d.column_valid), frames, seq,
                                      axis="row")
    assert not refined_rows.any() and np.isnan(py).all()


def test_bits_finer_than_the_camera_resolves_are_left_out_and_edges_win_the_precision_back():
    # A camera with ~1.5 of its pixels of blur, two projector columns a pixel: the two finest
    # bits average out. Requiring them invalidated almost every pixel; left out, the stripes are
    # 4 columns wide and their edges (bit 2's zero crossings) give sub-pixel columns again.
    seq = gray_code_sequence(256, 96)
    frames, map_x, map_y = _camera_view(seq, scale=0.5, offset=1.3, blur=3.0, noise=1.0)
    inside = (map_x > 6) & (map_x < 249) & (map_y > 6) & (map_y < 89)
    strict = decode_gray_code(frames, seq, options=GrayDecodeOptions(min_resolved_fraction=None))
    d = decode_gray_code(frames, seq)
    assert strict.column_step == 1 and strict.column_valid[inside].mean() < 0.05
    assert d.column_step == 4 and d.column_valid[inside].mean() > 0.9
    assert np.all(d.column[d.column_valid] % 4 == 0)
    px, refined = refine_stripes(d.column, d.column_valid, frames, seq, axis="col", step=d.column_step)
    ok = inside & d.column_valid
    assert refined[ok].mean() > 0.8
    assert np.median(np.abs(px - map_x)[ok & refined]) < 0.08     # measured 0.037 (of a 4-column stripe)
    # Unrefined pixels keep their stripe's centre, not its first column.
    centre, _ = refine_stripes(d.column, d.column_valid & ~refined, frames, seq, axis="col", step=4)
    assert np.nanmedian(np.abs(centre - map_x)[ok & ~refined]) < 2.0
