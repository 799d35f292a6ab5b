"""The default matcher against tuned StereoSGBM on real Middlebury pairs it was never tuned on (Venus, Teddy).

Figures from ``benchmarks/stereo.py`` (bad-2.0, unmatched pixels counted as bad): Venus SGM 1.00% (1.11%
without its slanted-plane refinement of the filled pixels), StereoSGBM 2.04% (ratio 0.49); Teddy SGM 8.37%
(10.80% without), StereoSGBM 12.64% (ratio 0.66): see the README.
"""

import numpy as np
import pytest

from scanner.stereo import match
from tests.paths import SHARED_DATA

VENUS = SHARED_DATA / "stereo" / "venus"
TEDDY = SHARED_DATA / "stereo" / "teddy"


def _bad2(folder, scale: float, max_disp: int, method: str) -> float:
    """bad-2.0 (unmatched counted as bad) of ``method`` on the im2/im6 pair in ``folder``."""
    import cv2

    left = cv2.imread(str(folder / "im2.png"), cv2.IMREAD_COLOR)[..., ::-1]
    right = cv2.imread(str(folder / "im6.png"), cv2.IMREAD_COLOR)[..., ::-1]
    truth = cv2.imread(str(folder / "disp2.pgm"), cv2.IMREAD_UNCHANGED).astype(np.float32) / scale
    known = truth > 0
    d = match(left, right, method=method, max_disp=max_disp).disparity
    return float(np.mean((~np.isfinite(d) | (np.abs(d - truth) > 2.0))[known]))


@pytest.mark.skipif(not VENUS.is_dir(), reason="shared stereo data not present")
def test_sgm_beats_tuned_sgbm_on_venus():
    ours, theirs = _bad2(VENUS, 8.0, 32, "sgm"), _bad2(VENUS, 8.0, 32, "sgbm")
    assert ours < 0.015, ours                      # measured 0.0100
    assert ours <= 0.8 * theirs, (ours, theirs)    # measured 0.49 x


@pytest.mark.slow
@pytest.mark.skipif(not TEDDY.is_dir(), reason="shared stereo data not present")
def test_sgm_on_teddy_pins_the_readme_figure():
    ours, theirs = _bad2(TEDDY, 4.0, 64, "sgm"), _bad2(TEDDY, 4.0, 64, "sgbm")
    assert ours < 0.095, ours                      # measured 0.0837 (0.108 without the plane refinement)
    assert ours <= 0.8 * theirs, (ours, theirs)    # measured 0.66 x (tuned StereoSGBM 0.126)
