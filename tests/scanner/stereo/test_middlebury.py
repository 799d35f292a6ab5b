"""The default matcher against tuned StereoSGBM on a real Middlebury pair it was never tuned on (Venus).

Figures from ``benchmarks/stereo.py`` (bad-2.0, unmatched pixels counted as bad): SGM 1.11% (1.29% without
its weighted median of the filled pixels), StereoSGBM 2.04% (ratio 0.54). Teddy, the other untuned pair,
gives 10.8% and 12.6% (ratio 0.85, short of the 0.8 asked): see the README.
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
    assert ours < 0.022, ours                      # measured 0.0111
    assert ours <= 0.8 * theirs, (ours, theirs)    # measured 0.54 x


@pytest.mark.slow
@pytest.mark.skipif(not TEDDY.is_dir(), reason="shared stereo data not present")
def test_sgm_on_teddy_pins_the_readme_figure():
    ours = _bad2(TEDDY, 4.0, 64, "sgm")
    assert ours < 0.2, ours                        # measured 0.108; tuned StereoSGBM 0.126 (ratio 0.85, not 0.8)
