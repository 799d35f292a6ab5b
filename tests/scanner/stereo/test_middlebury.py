"""The default matcher against tuned StereoSGBM on a real Middlebury pair it was never tuned on (Venus).

Figures from ``benchmarks/stereo.py`` (bad-2.0, unmatched pixels counted as bad): SGM 1.29%, StereoSGBM
2.04% (ratio 0.63). Teddy, the other untuned pair, gives 10.7% and 12.6% (ratio 0.85, short of the 0.8
asked): see the README.
"""

import numpy as np
import pytest

from scanner.stereo import match
from tests.paths import SHARED_DATA

VENUS = SHARED_DATA / "stereo" / "venus"


@pytest.mark.skipif(not VENUS.is_dir(), reason="shared stereo data not present")
def test_sgm_beats_tuned_sgbm_on_venus():
    import cv2

    left = cv2.imread(str(VENUS / "im2.png"), cv2.IMREAD_COLOR)[..., ::-1]
    right = cv2.imread(str(VENUS / "im6.png"), cv2.IMREAD_COLOR)[..., ::-1]
    truth = cv2.imread(str(VENUS / "disp2.pgm"), cv2.IMREAD_UNCHANGED).astype(np.float32) / 8.0
    known = truth > 0

    def bad2(method):
        d = match(left, right, method=method, max_disp=32).disparity
        return float(np.mean((~np.isfinite(d) | (np.abs(d - truth) > 2.0))[known]))

    ours, theirs = bad2("sgm"), bad2("sgbm")
    assert ours < 0.026, ours                      # measured 0.0129
    assert ours <= 0.8 * theirs, (ours, theirs)    # measured 0.63 x
