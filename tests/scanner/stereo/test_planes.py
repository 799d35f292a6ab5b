"""Slanted-plane refinement: robust plane fits, colour segments, and SGM on piecewise-planar scenes."""

import numpy as np

from scanner.stereo import match
from scanner.stereo.planes import PlaneOptions, fit_planes, refine_with_planes, segment
from tests.scanner.stereo.planar_scenes import scene


def test_fit_planes_recovers_planes_through_outliers():
    rng = np.random.default_rng(0)
    h, w = 60, 80
    ys, xs = np.mgrid[0:h, 0:w]
    labels = (xs >= 40).astype(np.int32)
    truth = np.where(labels == 0, 10 + 0.1 * xs - 0.05 * ys, 30 - 0.2 * xs + 0.08 * ys)
    disp = truth + rng.normal(0, 0.2, truth.shape)
    wrong = rng.uniform(size=truth.shape) < 0.3               # 30% gross mismatches
    disp[wrong] = rng.uniform(0, 40, wrong.sum())
    support = rng.uniform(size=truth.shape) < 0.8
    planes, inliers, total = fit_planes(disp.astype(np.float32), support, labels, inlier_px=1.0, stride=1)
    np.testing.assert_allclose(planes[0], [10, 0.1, -0.05], atol=0.05)
    np.testing.assert_allclose(planes[1], [30, -0.2, 0.08], atol=0.1)
    assert np.all(inliers / total > 0.6) and np.all(inliers / total < 0.8)


def test_segments_do_not_cross_a_colour_edge():
    img = np.zeros((80, 100, 3), np.uint8)
    img[:, :50] = (200, 60, 60)
    img[:, 50:] = (60, 60, 200)
    img = np.clip(img + np.random.default_rng(1).normal(0, 3, img.shape), 0, 255).astype(np.uint8)
    superpixels, merged = segment(img)
    for labels in (superpixels, merged):
        left, right = set(np.unique(labels[:, :48])), set(np.unique(labels[:, 52:]))
        assert not left & right
    assert len(np.unique(merged)) < len(np.unique(superpixels)) / 5     # uniform halves merge into few regions


def test_holes_on_a_slanted_plane_take_the_plane():
    h, w = 80, 100
    ys, xs = np.mgrid[0:h, 0:w]
    truth = (12 + 0.15 * xs + 0.1 * ys).astype(np.float32)
    img = np.full((h, w, 3), 120, np.uint8)
    filled = np.zeros((h, w), bool)
    filled[20:60, 30:70] = True                                  # a large hole, filled fronto-parallel
    disp = truth.copy()
    disp[filled] = 20.0
    out, replaced = refine_with_planes(disp, filled, img, min_disp=0, max_disp=64)
    assert replaced[filled].all() and not replaced[~filled].any()
    assert np.abs(out - truth).max() < 0.05
    # An occluded pixel keeps its background fill when the plane would put it in front of it.
    occluded = filled.copy()
    out, replaced = refine_with_planes(disp, filled, img, min_disp=0, max_disp=64, occluded=occluded,
                                       options=PlaneOptions(occlusion_slack_px=1.0))
    assert not (replaced & (truth > disp + 1.1)).any()
    assert replaced[filled & (truth < disp + 0.9)].all()


def test_planes_help_sgm_on_weakly_textured_slanted_scenes():
    # Tuning figures (16 scenes): mean bad-2.0 11.05% without the planes, 6.48% with them; on the first
    # three 18.5% and 9.8%.
    bad = {True: [], False: []}
    for seed in (1, 2, 3):
        s = scene(seed)
        for planes in (True, False):
            d = match(s.left, s.right, max_disp=s.max_disp, options={"planes": planes}).disparity
            bad[planes].append(np.mean(~np.isfinite(d) | (np.abs(d - s.disparity) > 2.0)))
    assert np.mean(bad[True]) < 0.7 * np.mean(bad[False]), bad
    assert np.mean(bad[True]) < 0.15, bad


def test_planar_scenes_truth_maps_left_onto_right():
    import cv2

    s = scene(4, (120, 160), max_disp=40)
    h, w = s.disparity.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    warped = cv2.remap(s.right.astype(np.float32), xs - s.disparity, ys, cv2.INTER_LINEAR)
    # Away from occlusions and depth edges, the left pixel's colour is where the truth says it is in the right view.
    edges = cv2.dilate((cv2.Laplacian(s.disparity, cv2.CV_32F) ** 2 > 0.01).astype(np.uint8), np.ones((5, 5))) > 0
    keep = ~s.occluded & ~edges & (xs - s.disparity > 2)
    err = np.abs(warped - s.left.astype(np.float32)).mean(axis=2)[keep]
    wrong = cv2.remap(s.right.astype(np.float32), xs - s.disparity - 3, ys, cv2.INTER_LINEAR)
    err_wrong = np.abs(wrong - s.left.astype(np.float32)).mean(axis=2)[keep]
    assert keep.mean() > 0.5
    assert np.median(err) < 4.0 and np.median(err) < 0.5 * np.median(err_wrong), (np.median(err), np.median(err_wrong))
    assert 0.02 < s.occluded.mean() < 0.4
