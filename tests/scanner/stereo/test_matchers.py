"""Every matcher on synthetic pairs with known disparity: slanted planes, occlusion edges, gain changes."""

import numpy as np
import pytest

from calibration.errors import ScannerError
from scanner.stereo import make_options, match, matcher_names
from tests.scanner.stereo.synth import Layer, render_pair, slanted_scene

SCENE = slanted_scene((120, 160), seed=3)
#: Largest share of visible pixels wrong by more than 1 px (unmatched counted as wrong), and the
#: largest median error of the matched ones: about twice the measured figures (sgm 0.003 / 0.068 px,
#: block 0.023 / 0.036, dp 0.031 / 0.21, graphcut 0.006 / 0.069, sgbm 0.17 / 0.10: it leaves its
#: left border strip unmatched), with a floor of 1% for the shares.
LIMITS = {"sgm": (0.01, 0.14), "block": (0.05, 0.07), "dp": (0.06, 0.42), "graphcut": (0.012, 0.14),
          "sgbm": (0.35, 0.2)}


def _errors(result, pair):
    visible = ~pair.occluded
    err = np.abs(result.disparity - pair.disparity)
    bad = ~(np.isfinite(err) & (err <= 1.0))
    return float(bad[visible].mean()), float(np.nanmedian(err[visible & result.matched]))


@pytest.mark.parametrize("method", matcher_names())
def test_each_matcher_recovers_slanted_planes_with_occlusion_edges(method):
    result = match(SCENE.left, SCENE.right, method=method, max_disp=SCENE.max_disp)
    assert result.shape == SCENE.left.shape
    bad, median = _errors(result, SCENE)
    max_bad, max_median = LIMITS[method]
    assert bad < max_bad, f"{method}: {bad:.3f} of the visible pixels wrong by >1 px"
    assert median < max_median, f"{method}: median error {median:.3f} px"
    assert np.all(result.confidence[~result.valid] == 0)
    assert ((result.confidence >= 0) & (result.confidence <= 1)).all()


@pytest.mark.parametrize("method", ["sgm", "block", "dp"])
def test_the_left_right_check_rejects_occluded_pixels(method):
    result = match(SCENE.left, SCENE.right, method=method, max_disp=SCENE.max_disp,
                   options={"fill": False})
    # Pixels hidden from the right view (beside the disc and the rectangle, and the left border
    # strip) mostly fail the check; visible ones mostly pass.
    assert (~result.matched[SCENE.occluded]).mean() > 0.6
    assert result.matched[~SCENE.occluded].mean() > 0.85


def test_sgm_fills_occlusions_with_the_background_and_marks_them():
    result = match(SCENE.left, SCENE.right, method="sgm", max_disp=SCENE.max_disp)
    assert result.filled.any() and result.share_valid > 0.99
    assert np.all(result.confidence[result.filled] == 0)
    # Filled occluded pixels take the surface behind: within 2 px of the truth there for most.
    occ = SCENE.occluded & result.filled
    err = np.abs(result.disparity - SCENE.disparity)[occ]
    assert np.mean(err <= 2.0) > 0.7


def test_sgm_sixteen_paths_and_census_cost_work_too():
    for options in ({"directions": 16}, {"cost": "census", "subpixel": "parabola"}):
        bad, median = _errors(match(SCENE.left, SCENE.right, method="sgm", max_disp=SCENE.max_disp,
                                    options=options), SCENE)
        assert bad < 0.04 and median < 0.2, options


def test_census_and_ncc_survive_a_brightness_change_that_breaks_sad_and_ssd():
    # The right camera sees low-contrast texture through vignetting (gain 0.4..1 across) and an offset.
    ramp = np.linspace(0.4, 1.0, 140)[None, :]
    pair = render_pair([Layer(6.0, 0.02, seed=5, contrast=0.3), Layer(12.0, box=(50, 30, 110, 90), seed=6, contrast=0.3)],
                       (100, 140), gain_right=ramp, offset_right=40.0)
    bad = {cost: _errors(match(pair.left, pair.right, method="block", max_disp=pair.max_disp,
                               options={"cost": cost, "lr_max_diff": -1.0}), pair)[0]
           for cost in ("sad", "ssd", "ncc", "census")}
    # Measured: sad 0.36, ssd 0.13, ncc 0.017, census 0.009.
    assert bad["sad"] > 0.18 and bad["ssd"] > 0.06, bad
    assert bad["ncc"] < 0.04 and bad["census"] < 0.04, bad


def test_block_matching_fails_on_an_untextured_surface_and_its_confidence_says_so():
    # A flat, texture-free rectangle in front: every disparity costs the same there.
    pair = render_pair([Layer(6.0, seed=7), Layer(12.0, box=(40, 30, 110, 90), contrast=0.0, seed=8)],
                       (100, 140), noise=0.5)
    inside = np.zeros(pair.left.shape, bool)
    inside[35:85, 50:100] = True
    raw = match(pair.left, pair.right, method="block", max_disp=pair.max_disp, options={"lr_max_diff": -1.0})
    err = np.abs(raw.disparity - pair.disparity)
    assert np.mean(err[inside] > 1) > 0.5, "winner-take-all is noise on a bare surface"       # measured 0.82
    textured = ~inside & ~pair.occluded
    assert np.median(raw.confidence[inside]) < 0.2 * np.median(raw.confidence[textured])   # 0.06 vs 1.0
    # The left-right check alone cannot tell: a bare plane matches itself consistently at many
    # disparities (measured: 59% of it passes).
    checked = match(pair.left, pair.right, method="block", max_disp=pair.max_disp)
    assert checked.matched[inside].mean() < 0.8


def test_block_matching_is_ambiguous_on_repetitive_texture():
    # Stripes of period 6 px on the front layer: disparities 6 px apart cost the same.
    pair = render_pair([Layer(4.0, seed=9), Layer(14.0, box=(30, 20, 120, 80), period_px=6.0, seed=10)], (100, 150),
                       noise=0.5)
    inside = np.zeros(pair.left.shape, bool)
    inside[25:75, 40:110] = True
    r = match(pair.left, pair.right, method="block", max_disp=28, options={"lr_max_diff": -1.0, "cost": "ssd"})
    err = (r.disparity - pair.disparity)[inside]
    wrong = np.abs(err) > 1
    assert wrong.mean() > 0.1                                                   # measured 0.22
    period_multiple = np.abs(err[wrong] / 6.0 - np.round(err[wrong] / 6.0)) < 0.25
    assert period_multiple.mean() > 0.8, "the wrong matches are whole periods away"


def test_window_matching_fattens_the_foreground_at_occlusion_edges():
    pair = render_pair([Layer(4.0, seed=11), Layer(16.0, box=(60, 0, 140, 100), seed=12)], (100, 160))
    # Just left of the foreground's left edge (x < 60) the background is visible in the left image.
    strip = np.zeros(pair.left.shape, bool)
    strip[10:90, 52:60] = True
    big = match(pair.left, pair.right, method="block", max_disp=24, options={"window": (15, 15), "lr_max_diff": -1.0})
    small = match(pair.left, pair.right, method="block", max_disp=24, options={"window": (5, 5), "lr_max_diff": -1.0})
    fat = lambda r: np.mean(np.abs(r.disparity - 16.0)[strip] < 1.5)
    assert fat(big) > 0.3 and fat(big) > fat(small) + 0.2


def test_negative_and_offset_disparity_ranges():
    pair = render_pair([Layer(-6.0, 0.01, seed=13), Layer(3.0, box=(40, 30, 100, 80), seed=14)], (100, 140))
    r = match(pair.left, pair.right, method="sgm", min_disp=-10, max_disp=8)
    bad, median = _errors(r, pair)
    assert bad < 0.05 and median < 0.2


def test_bad_input_is_a_clear_error():
    a = SCENE.left
    with pytest.raises(ScannerError, match="one size"):
        match(a, a[:, :-4], max_disp=16)
    with pytest.raises(ScannerError, match="max-disp"):
        match(a, a, max_disp=1)
    with pytest.raises(ScannerError, match="out of range"):
        match(a, a, max_disp=1000)
    with pytest.raises(ScannerError, match="unknown stereo matcher"):
        match(a, a, method="magic", max_disp=16)
    with pytest.raises(ScannerError, match="unknown option"):
        make_options("sgm", {"p3": 1})
    with pytest.raises(ScannerError, match="p1 < p2"):
        make_options("sgm", {"p1": 50, "p2": 10})


def test_weighted_median_puts_filled_disparities_on_the_colour_edge():
    from scanner.stereo.refine import weighted_median_fill

    h, w = 40, 80
    truth = np.where(np.arange(w)[None, :] >= 40, 20.0, 10.0) * np.ones((h, 1), np.float32)
    guide = np.where(truth > 15, 200.0, 50.0).astype(np.float32)
    filled = np.zeros((h, w), bool)
    filled[:, 37:43] = True                # an occlusion band run 3 px past the edge, filled with the background
    disp = np.where(filled, 10.0, truth).astype(np.float32)
    out = weighted_median_fill(disp, filled, guide, radius=9, step=1)
    np.testing.assert_array_equal(out[~filled], disp[~filled])           # matched pixels are kept
    assert np.mean(out[filled] == truth[filled]) > 0.95                  # the step is back on the edge
    grey = weighted_median_fill(disp, filled, np.zeros((h, w), np.float32), radius=9, step=1)
    assert np.mean(grey[filled] == truth[filled]) < 0.8                  # without colour, only distance decides
