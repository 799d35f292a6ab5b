"""Spacetime stereo on the real vase sequence (32 pairs under changing stripes; no ground truth):
a dense map that is left-right consistent and smooth."""

import cv2
import numpy as np
import pytest

from calibration.errors import ScannerError
from scanner.stereo.spacetime import SpacetimeOptions, match_sequence
from tests.paths import SHARED_DATA
from tests.scanner.stereo.synth import Layer, render_pair

VASE = SHARED_DATA / "stereo" / "spacetime_vase_active"


def _sequence():
    lefts = np.stack([cv2.imread(str(VASE / f"L_{i:02d}.png"), cv2.IMREAD_GRAYSCALE) for i in range(32)])
    rights = np.stack([cv2.imread(str(VASE / f"R_{i:02d}.png"), cv2.IMREAD_GRAYSCALE) for i in range(32)])
    # The right images are cropped narrower (553 vs 623 columns): pad them (dark, unmatched).
    rights = np.pad(rights, ((0, 0), (0, 0), (0, lefts.shape[2] - rights.shape[2])))
    half = lambda s: np.stack([cv2.resize(f, (f.shape[1] // 2, f.shape[0] // 2), interpolation=cv2.INTER_AREA)
                               for f in s])
    return half(lefts[:, 150:420]), half(rights[:, 150:420])


@pytest.mark.skipif(not VASE.is_dir(), reason="shared stereo data not present")
def test_the_vase_sequence_gives_a_consistent_smooth_map():
    lefts, rights = _sequence()
    lefts, rights = lefts[:16], rights[:16]             # half the sequence: the figures barely change
    result = match_sequence(lefts, rights, min_disp=-8, max_disp=64)
    lit = lefts.std(axis=0) > 2.0                      # pixels the patterns reach
    consistent = result.matched[lit].mean()            # passed the left-right check (and speckle filter)
    d = result.disparity
    inner = cv2.erode(result.matched.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    med = cv2.medianBlur(np.nan_to_num(d).astype(np.float32), 3)
    smooth = np.mean(np.abs(d - med)[inner] <= 0.5)    # within half a pixel of its 3x3 median
    # Measured (half resolution, rows 150..420, 16 pairs): 0.745 consistent, 0.998 smooth (32 pairs:
    # 0.756, 0.9986); a single pair: 0.03.
    assert consistent > 0.5, consistent
    assert smooth > 0.99, smooth
    # One frame pair alone, same windows: far fewer consistent matches (time is what disambiguates).
    single = match_sequence(lefts[:2], rights[:2], min_disp=-8, max_disp=64)
    assert single.matched[lit].mean() < consistent / 4


def test_spacetime_on_a_synthetic_sequence_and_bad_input():
    # A bare (untextured) plane lit by changing random patterns: each frame textures it differently.
    seq = [render_pair([Layer(5.0, 0.01, seed=100 + i), Layer(12.0, box=(40, 20, 100, 70), seed=200 + i)],
                       (90, 130), noise=1.0, seed=i) for i in range(6)]
    lefts = np.stack([p.left for p in seq])
    rights = np.stack([p.right for p in seq])
    r = match_sequence(lefts, rights, max_disp=20, options=SpacetimeOptions(window=(3, 3)))
    err = np.abs(r.disparity - seq[0].disparity)[~seq[0].occluded]
    assert np.mean(err <= 1) > 0.9
    with pytest.raises(ScannerError, match="one shape"):
        match_sequence(lefts, rights[:, :, :-2], max_disp=20)
    with pytest.raises(ScannerError, match="at least two"):
        match_sequence(lefts[:1], rights[:1], max_disp=20)
