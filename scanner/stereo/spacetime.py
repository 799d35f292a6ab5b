"""Spacetime stereo (Zhang, Curless & Seitz 2003; Davis, Ramamoorthi & Rusinkiewicz 2005): matching
a sequence of rectified pairs taken under changing projected light, with windows across time as
well as space.

Each pixel's intensities over the ``T`` frames form a temporal signature; with enough varied
patterns the signature alone is nearly unique, so the spatial window can shrink to a few pixels
(less fattening at depth edges) while matching stays reliable on surfaces without texture of
their own. The cost of a disparity is ``1 - NCC`` of the signatures, each normalised per pixel
over time (zero mean, unit norm: invariant to the surface's albedo and the ambient light), and
summed over a small spatial window; then winners, sub-pixel refinement and the left-right check
of :mod:`scanner.stereo.refine`. Pixels whose signature barely varies (no projected light
reaches them) are unknown. The correlations of a row are one matrix product of its signatures
(BLAS), of which the band of searched disparities is kept.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from calibration.errors import ScannerError
from scanner.stereo import refine
from scanner.stereo.costs import box_sum
from scanner.stereo.disparity import DisparityMap, check_range


@dataclass(frozen=True)
class SpacetimeOptions:
    """Options of :func:`match_sequence`.

    Attributes
    ----------
    window : (int, int)
        Spatial window (odd height, width) the temporal correlations are summed over.
    min_variation : float
        Pixels whose temporal standard deviation is below this (grey levels) are unknown.
    lr_max_diff : float
        Left-right check tolerance in pixels (negative: none).
    speckle_size : int
        Remove disconnected regions smaller than this (0: none).
    """

    window: tuple[int, int] = (5, 5)
    min_variation: float = 2.0
    lr_max_diff: float = 1.0
    speckle_size: int = 100


def _normalised(seq: np.ndarray, min_variation: float) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(seq, dtype=np.float32)
    s = s - s.mean(axis=0, keepdims=True)
    norm = np.sqrt((s * s).sum(axis=0))
    live = norm / np.sqrt(s.shape[0]) >= min_variation
    return s / np.where(live, norm, 1.0)[None], live


def match_sequence(lefts: np.ndarray, rights: np.ndarray, *, min_disp: int = 0, max_disp: int = 64,
                   options: SpacetimeOptions = SpacetimeOptions()) -> DisparityMap:
    """Disparities of a sequence of rectified pairs ``(T, H, W)`` each (same scene, changing light)."""
    a, b = np.asarray(lefts), np.asarray(rights)
    if a.ndim != 3 or a.shape != b.shape:
        raise ScannerError(f"spacetime stereo takes two (T, H, W) sequences of one shape, got {a.shape} and {b.shape}")
    if a.shape[0] < 2:
        raise ScannerError("spacetime stereo needs at least two frame pairs")
    h, w = a.shape[1:]
    min_disp, max_disp = check_range(min_disp, max_disp, w)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    la, live_l = _normalised(a, options.min_variation)
    lb, live_r = _normalised(b, options.min_variation)
    levels = max_disp - min_disp
    cost = np.ones((levels, h, w), np.float32)
    wh, ww = options.window
    # Per row, every left-right pair of signatures at once: a (W, T) x (T, W) matrix product (BLAS),
    # of which the band x - x' = d is kept; rows are taken in chunks to bound the memory.
    xs = np.arange(w)
    ds = min_disp + np.arange(levels)
    xr = xs[None, :] - ds[:, None]                                 # (D, W): the right column of each match
    inside = (xr >= 0) & (xr < w)
    xr = np.clip(xr, 0, w - 1)
    left_rows = np.ascontiguousarray(la.transpose(1, 2, 0))       # (H, W, T)
    right_rows = np.ascontiguousarray(lb.transpose(1, 0, 2))      # (H, T, W)
    chunk = max(1, int(2e7 // (w * w)))
    for y0 in range(0, h, chunk):
        prod = np.matmul(left_rows[y0:y0 + chunk], right_rows[y0:y0 + chunk])     # (rows, W, W')
        band = prod[:, xs[None, :], xr]                                          # (rows, D, W)
        cost[:, y0:y0 + chunk] = np.where(inside[None], 1.0 - band, 1.0).transpose(1, 0, 2)
    cost = box_sum(cost, wh // 2, ww // 2) / np.float32(wh * ww)
    timings["cost"] = time.perf_counter() - t0
    out = refine.finish(cost, min_disp=min_disp, max_disp=max_disp, subpixel="parabola",
                        lr_max_diff=options.lr_max_diff, speckle_size=options.speckle_size, timings=timings)
    dead = ~live_l
    out.disparity[dead] = np.nan
    out.confidence[dead] = 0.0
    del live_r
    return out
