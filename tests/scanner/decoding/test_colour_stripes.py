"""The De Bruijn colour-stripe pattern and its multi-pass DP decoder, on synthetic frames with a known warp."""

import cv2
import numpy as np
import pytest

from scanner.decoding.colour.decode import (
    ColourDecodeOptions,
    colour_stripe_sequence,
    de_bruijn,
    decode_colour_stripes,
    mixed_transitions,
)


def test_de_bruijn_has_every_window_once():
    seq = de_bruijn(7, 3)
    assert len(seq) == 343
    cyc = np.r_[seq, seq[:2]]
    windows = {tuple(cyc[i:i + 3]) for i in range(len(seq))}
    assert len(windows) == 343


def test_pattern_neighbours_differ_and_windows_are_unique():
    s = colour_stripe_sequence(1024, 768, stripe_px=8)
    assert s.count == 128
    t = s.transitions
    assert (np.abs(t).sum(axis=1) > 0).all()           # no two neighbouring stripes share a colour
    windows = [tuple(t[i:i + 3].ravel()) for i in range(len(t) - 2)]
    assert len(set(windows)) == len(windows)
    img = s.image()
    assert img.shape == (768, 1024, 3) and set(np.unique(img)) <= {0, 255}
    # The boundary after stripe i is between projector columns 8(i+1)-1 and 8(i+1).
    assert (img[0, 7] != img[0, 8]).any() and (img[0, 6] == img[0, 7]).all()


def test_too_many_stripes_is_refused():
    with pytest.raises(ValueError, match="wider stripes"):
        colour_stripe_sequence(4000, 10, stripe_px=2)


def _synthetic(seq, *, h=240, w=320, seed=0, patches=(6, 8), albedo_range=(0.2, 1.0), noise=0.01):
    """A camera frame of the pattern through a known smooth warp, on a multi-coloured surface."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    truth = 150 + xx * 1.2 + 10 * np.sin(xx / 45.0 + yy / 35.0) + yy * 0.1
    pattern = seq.image().astype(np.float32) / 255
    cam = cv2.remap(pattern, truth, yy * 2.0, cv2.INTER_LINEAR)
    albedo = cv2.resize(rng.uniform(*albedo_range, patches + (3,)).astype(np.float32), (w, h),
                        interpolation=cv2.INTER_NEAREST)
    linear = cv2.GaussianBlur(cam * albedo * 0.8 + 0.02 * albedo, (0, 0), 0.9)
    linear = np.clip(linear + rng.normal(0, noise, linear.shape).astype(np.float32), 0, 1)
    return (linear ** (1 / 2.2) * 255 + 0.5).astype(np.uint8), truth


def test_decodes_multicoloured_surface_to_subpixel_columns():
    seq = colour_stripe_sequence(1024, 768, stripe_px=8)
    frame, truth = _synthetic(seq)
    dec = decode_colour_stripes(frame, seq)
    ok = np.isfinite(dec.projector_x)
    err = np.abs(dec.projector_x - truth)[ok]
    assert ok.mean() > 0.95
    assert np.median(err) < 0.15
    assert (err > 1).mean() < 0.02
    assert (dec.confidence[ok] > 0).all() and (dec.confidence[~ok] == 0).all()


def test_gamma_linearisation_matters():
    """Located on gamma-encoded values, blurred edges shift towards their dark side."""
    seq = colour_stripe_sequence(1024, 768, stripe_px=8)
    frame, truth = _synthetic(seq, seed=1)
    good = decode_colour_stripes(frame, seq)
    bad = decode_colour_stripes(frame, seq, options=ColourDecodeOptions(camera_gamma=1.0))
    e_good = np.nanmedian(np.abs(good.projector_x - truth))
    e_bad = np.nanmedian(np.abs(bad.projector_x - truth))
    assert e_good < 0.6 * e_bad


def test_occlusion_reorders_stripes_second_pass_recovers_them():
    """A band showing stripes from further right in the pattern (an occlusion breaks the order along
    the row): the first pass takes one ordered chain, the second recovers the other side."""
    seq = colour_stripe_sequence(1024, 768, stripe_px=8)
    _, truth = _synthetic(seq, seed=2)
    h, w = truth.shape
    yy = np.mgrid[0:h, 0:w][0].astype(np.float32)
    truth[:, 200:280] += 350            # columns no other part of the row shows
    cam = cv2.remap(seq.image().astype(np.float32) / 255, truth, yy * 2.0, cv2.INTER_LINEAR) * 0.8
    frame = (np.clip(cv2.GaussianBlur(cam, (0, 0), 0.9), 0, 1) ** (1 / 2.2) * 255 + 0.5).astype(np.uint8)
    results = {}
    # The DP passes alone (without the chain vote, run growing and vertical fill that follow them).
    dp_only = {"chain_support": 0, "grow_steps": 0, "spacing_ratio": 0.0, "fill_rows": 0}
    for passes in (1, 2):
        dec = decode_colour_stripes(frame, seq, options=ColourDecodeOptions(passes=passes, **dp_only))
        ok = np.isfinite(dec.projector_x)
        wrong = (np.abs(dec.projector_x - truth)[ok] > 1).mean()
        results[passes] = (ok.mean(), wrong)
    assert results[2][0] > results[1][0] + 0.02
    assert results[2][1] < 0.5 * results[1][1]
    assert results[2][1] < 0.04
    dec = decode_colour_stripes(frame, seq)
    ok = np.isfinite(dec.projector_x)
    assert ok.mean() >= results[2][0] - 0.01
    assert (np.abs(dec.projector_x - truth)[ok] > 1).mean() < 0.04


def test_grey_frame_is_refused():
    seq = colour_stripe_sequence(64, 8, stripe_px=8)
    with pytest.raises(ValueError, match="colour camera"):
        decode_colour_stripes(np.zeros((8, 8), np.uint8), seq)


def test_dark_frame_decodes_nothing():
    seq = colour_stripe_sequence(1024, 768, stripe_px=8)
    dec = decode_colour_stripes(np.zeros((40, 60, 3), np.uint8), seq)
    assert not np.isfinite(dec.projector_x).any() and dec.edges_found == 0


def test_edges_are_not_pulled_towards_the_dark_side():
    """Blurred dark-to-bright and bright-to-dark steps at known sub-pixel positions, gamma-encoded."""
    from scipy.special import erf
    rng = np.random.default_rng(3)
    h, w = 300, 48
    edge = 22.0 + rng.uniform(0, 1, h)
    xx = np.arange(w)[None, :]
    step = 0.5 * (1 + erf((xx - edge[:, None]) / (1.1 * np.sqrt(2))))
    for linear in (0.05 + 0.6 * step, 0.65 - 0.6 * step):
        frame = np.repeat(((linear ** (1 / 2.2)) * 255 + 0.5).astype(np.uint8)[:, :, None], 3, axis=2)
        seq = colour_stripe_sequence(64, 8, stripe_px=8)
        dec = decode_colour_stripes(frame, seq, options=ColourDecodeOptions(min_run=99))
        near = np.abs(dec.edge_x - edge[dec.edge_rows]) < 1.5
        assert near.sum() > 0.9 * h
        assert abs(np.median(dec.edge_x[near] - edge[dec.edge_rows[near]])) < 0.02


def test_mixed_transitions_never_repeat_or_go_black():
    t = mixed_transitions(170)
    assert (t[1:] != t[:-1]).all() and set(t.tolist()) <= set(range(1, 8))
    assert len({tuple(t[i:i + 3]) for i in range(len(t) - 2)}) == len(t) - 2
    s = colour_stripe_sequence(1024, 10, stripe_px=6, mixed=True)
    assert (s.colours.sum(axis=1) > 0).all()
    assert np.array_equal(s.transitions, np.diff(s.colours.astype(np.int8), axis=0))
