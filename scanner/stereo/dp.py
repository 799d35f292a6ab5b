"""Scanline dynamic programming with an occlusion cost (the seeds' DP; Cox et al. 1996, Bobick &
Intille 1999), matched in both directions and cross-checked.

Along each rectified row, a monotone path through the (left column, right column) grid
pairs pixels one to one: a diagonal move matches left pixel ``i`` with right pixel ``j``
(disparity ``i - j``) at the window cost of that match, a horizontal or vertical move leaves a
left or a right pixel unmatched (occluded) at the occlusion cost. In disparity-space
coordinates ``V(i, d) = min(V(i-1, d) + C(i-1, d), V(i-1, d-1) + occ, V(i, d+1) + occ)``; the
last term, within one column, is a reverse cumulative minimum of ``V + occ * d``, so a whole
row of the image (all rows at once, every disparity) advances with a few numpy operations per
column, and the optimum is traced back with the decisions kept per state. The ordering
constraint is built in; rows are independent, hence the streaks the seeds show.

Both directions: the pair is matched with the left image as reference and, mirrored, with the
right as reference; left pixels whose two matches disagree (or that either pass left
unmatched) are rejected, as in the left-right check of the other matchers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from scanner.stereo import refine
from scanner.stereo.costs import box_sum, cost_volume
from scanner.stereo.disparity import DisparityMap, check_pair, check_range


@dataclass(frozen=True)
class DPOptions:
    """Options of :func:`match`.

    Attributes
    ----------
    occlusion : float
        Cost of leaving a pixel unmatched, in units of the normalised match cost (0..1).
    census_window, window : (int, int)
        Census signature window and the window its Hamming distances are averaged over.
    lr_max_diff : float
        Tolerance of the cross-check between the two directions (pixels); negative: left only.
    fill : bool
        Interpolate rejected and occluded pixels (marked ``filled``).
    """

    occlusion: float = 0.2
    census_window: tuple[int, int] = (5, 7)
    window: tuple[int, int] = (3, 3)
    lr_max_diff: float = 1.0
    fill: bool = False


def scanline_dp(cost: np.ndarray, occlusion: float) -> np.ndarray:
    """The optimal monotone matching of every row of a (D, H, W) cost volume: (H, W) level indices,
    -1 where the left pixel is left unmatched."""
    levels, h, w = cost.shape
    cost = np.ascontiguousarray(cost.transpose(2, 1, 0))        # (W, H, D): one column of every row
    occ = np.float32(occlusion)
    ramp = occ * np.arange(levels, dtype=np.float32)
    v = np.zeros((h, levels), np.float32)                       # free start: any alignment
    skip_left = np.empty((w, h, levels), bool)                  # state reached by leaving left i-1 unmatched
    from_right = np.empty((w, h, levels), bool)                 # state reached from (i, d + 1)
    inf = np.float32(np.inf)
    for i in range(1, w + 1):
        match = v + cost[i - 1]
        occluded = np.empty_like(v)
        occluded[:, 0] = inf
        occluded[:, 1:] = v[:, :-1] + occ
        skip = occluded < match
        a = np.where(skip, occluded, match)
        b = a + ramp
        run = np.minimum.accumulate(b[:, ::-1], axis=1)[:, ::-1]
        from_right[i - 1] = run < b
        skip_left[i - 1] = skip
        v = run - ramp
    rows = np.arange(h)
    i = np.full(h, w, np.int64)
    d = np.argmin(v, axis=1)
    out = np.full((h, w), -1, np.int64)
    while True:
        active = i > 0
        if not active.any():
            break
        r, ii, dd = rows[active], i[active], d[active]
        fr = from_right[ii - 1, r, dd]
        sk = skip_left[ii - 1, r, dd] & ~fr
        mt = ~fr & ~sk
        out[r[mt], ii[mt] - 1] = dd[mt]
        d[r[fr]] += 1
        d[r[sk]] -= 1
        i[r[sk | mt]] -= 1
    return out


def _normalised_cost(a, b, min_disp, levels, options: DPOptions) -> np.ndarray:
    bits = options.census_window[0] * options.census_window[1] - 1
    raw = cost_volume(a, b, cost="census", min_disp=min_disp, levels=levels, census_window=options.census_window)
    wh, ww = options.window
    return box_sum(raw, wh // 2, ww // 2) / np.float32(bits * wh * ww)


def match(left, right, *, min_disp: int = 0, max_disp: int = 64, options: DPOptions = DPOptions()) -> DisparityMap:
    """Scanline DP of a rectified pair, in both directions, cross-checked."""
    a, b = check_pair(left, right)
    min_disp, max_disp = check_range(min_disp, max_disp, a.shape[1])
    levels = max_disp - min_disp
    timings: dict[str, float] = {}
    t = time.perf_counter()
    cost = _normalised_cost(a, b, min_disp, levels, options)
    timings["cost"] = time.perf_counter() - t
    t = time.perf_counter()
    k = scanline_dp(cost, options.occlusion)
    disp = np.where(k >= 0, k + min_disp, np.nan).astype(np.float32)
    conf_cost = np.take_along_axis(cost, np.maximum(k, 0)[None], axis=0)[0]
    confidence = np.where(k >= 0, np.clip(1.0 - 2.0 * conf_cost, 0.0, 1.0), 0.0).astype(np.float32)
    why = np.where(k >= 0, 0, refine.OCCLUDED).astype(np.uint8)
    if options.lr_max_diff >= 0:
        # Right reference: mirror both images; the right image's pixel x matches the left's x + d.
        mirrored = _normalised_cost(b[:, ::-1].copy(), a[:, ::-1].copy(), min_disp, levels, options)
        kr = scanline_dp(mirrored, options.occlusion)[:, ::-1]
        disp_right = np.where(kr >= 0, kr + min_disp, np.nan).astype(np.float32)
        checked, why_lr = refine.lr_check(disp, disp_right, float(options.lr_max_diff))
        why = np.where(np.isfinite(checked), 0, np.where(why > 0, why, why_lr)).astype(np.uint8)
        disp = checked
    timings["dp"] = time.perf_counter() - t
    confidence = np.where(np.isfinite(disp), confidence, 0.0).astype(np.float32)
    filled = np.zeros(disp.shape, bool)
    if options.fill:
        disp, filled = refine.fill_holes(disp, why)
    return DisparityMap(disp, confidence, min_disp, max_disp, filled, timings)
