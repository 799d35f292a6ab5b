"""Post-processing of disparity maps, shared by the matchers: winner selection with sub-pixel
refinement, the right view's disparities, left-right consistency, speckle removal, hole filling.

Whole-array numpy; speckle removal is OpenCV's ``filterSpeckles`` (the connected-component
filter StereoSGBM applies).
"""

from __future__ import annotations

import time
import warnings

import cv2
import numpy as np

from scanner.stereo.disparity import DisparityMap

SUBPIXEL = ("none", "parabola", "equiangular")


def winners(cost: np.ndarray, min_disp: int, *, subpixel: str = "parabola",
            exclusion: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel of a (D, H, W) cost volume: the disparity of the lowest cost (sub-pixel), the lowest
    cost, and the lowest cost more than ``exclusion`` levels away from it (the runner-up).

    ``subpixel``: a parabola or an equiangular (symmetric V, better for census costs whose
    minimum is a kink) through the three costs around the minimum; ``none``. The volume is
    left unchanged.
    """
    if subpixel not in SUBPIXEL:
        raise ValueError(f"subpixel must be one of {SUBPIXEL}, got {subpixel!r}")
    levels = cost.shape[0]
    k0 = np.argmin(cost, axis=0)
    kk = k0[None]
    best = np.take_along_axis(cost, kk, axis=0)[0].astype(np.float32)
    disp = (k0 + min_disp).astype(np.float32)
    around = np.clip(kk + np.arange(-exclusion, exclusion + 1)[:, None, None], 0, levels - 1)
    saved = np.take_along_axis(cost, around, axis=0)
    if subpixel != "none" and levels >= 3:
        inner = (k0 > 0) & (k0 < levels - 1)
        cm = saved[exclusion - 1].astype(np.float32)
        cp = saved[exclusion + 1].astype(np.float32)
        den = cm - 2.0 * best + cp if subpixel == "parabola" else np.maximum(cm - best, cp - best)
        with np.errstate(divide="ignore", invalid="ignore"):
            off = np.where(inner & (den > 0), 0.5 * (cm - cp) / np.where(den > 0, den, 1.0), 0.0)
        disp += np.clip(off, -0.5, 0.5).astype(np.float32)
    # The runner-up: hide the minimum's neighbourhood, take the minimum, put the values back.
    big = np.iinfo(cost.dtype).max if np.issubdtype(cost.dtype, np.integer) else np.inf
    np.put_along_axis(cost, around, big, axis=0)
    second = cost.min(axis=0).astype(np.float32)
    np.put_along_axis(cost, around, saved, axis=0)
    return disp, best, second


def right_disparities(cost: np.ndarray, min_disp: int) -> np.ndarray:
    """Whole-pixel disparities of the right view from the left cost volume (Hirschmüller 2008):
    right pixel ``xr`` takes the level ``k`` minimising ``cost[k, y, xr + min_disp + k]``; NaN where
    no level lands inside the left image."""
    levels, h, w = cost.shape
    big = np.iinfo(cost.dtype).max if np.issubdtype(cost.dtype, np.integer) else np.inf
    best = np.full((h, w), big, cost.dtype)
    arg = np.full((h, w), -1, np.int32)
    for k in range(levels):
        d = min_disp + k
        a, b = max(0, -d), min(w, w - d)          # right columns whose left match x = xr + d is inside
        if b <= a:
            continue
        c = cost[k, :, a + d:b + d]
        better = c < best[:, a:b]
        np.copyto(best[:, a:b], c, where=better)
        np.copyto(arg[:, a:b], k, where=better)
    out = (arg + min_disp).astype(np.float32)
    out[arg < 0] = np.nan
    return out


#: Classes of rejected pixels (:func:`lr_check`).
OCCLUDED, MISMATCHED = 1, 2


def lr_check(disp_left: np.ndarray, disp_right: np.ndarray, max_diff: float) -> tuple[np.ndarray, np.ndarray]:
    """Left disparities that the right view confirms: ``|dL(x) - dR(x - dL(x))| <= max_diff``.

    Returns the checked map (NaN where rejected) and an (H, W) uint8 class per pixel: 0 kept,
    :data:`OCCLUDED` (the right pixel matched something nearer, or lies outside the image),
    :data:`MISMATCHED` (anything else, including pixels that had no disparity).
    """
    h, w = disp_left.shape
    finite = np.isfinite(disp_left)
    xr = np.floor(np.arange(w)[None, :] - np.where(finite, disp_left, 0.0) + 0.5).astype(np.int64)
    inside = finite & (xr >= 0) & (xr < w)
    dr = np.take_along_axis(disp_right, np.clip(xr, 0, w - 1), axis=1)
    ok = inside & np.isfinite(dr) & (np.abs(disp_left - dr) <= max_diff)
    why = np.zeros((h, w), np.uint8)
    why[~ok] = MISMATCHED
    why[finite & ~inside] = OCCLUDED
    why[inside & ~ok & np.isfinite(dr) & (dr > disp_left)] = OCCLUDED
    return np.where(ok, disp_left, np.nan).astype(np.float32), why


def remove_speckles(disp: np.ndarray, *, max_size: int, max_diff: float) -> np.ndarray:
    """NaN out connected regions of fewer than ``max_size`` pixels whose neighbours differ by at most
    ``max_diff`` (OpenCV's ``filterSpeckles`` on disparities in 1/16 pixel)."""
    if max_size <= 0:
        return disp
    valid = np.isfinite(disp)
    if not valid.any():
        return disp
    lo = float(disp[valid].min())
    fixed = np.where(valid, np.round((disp - lo) * 16.0), -1).clip(-1, 32767).astype(np.int16)
    cv2.filterSpeckles(fixed, -1, int(max_size), max(1, round(max_diff * 16)))
    out = disp.copy()
    out[fixed == -1] = np.nan
    return out


def _nearest_along_rows(disp: np.ndarray, reverse: bool) -> np.ndarray:
    """Per pixel, the nearest known disparity on its row to the left (or right when ``reverse``)."""
    d = disp[:, ::-1] if reverse else disp
    w = d.shape[1]
    idx = np.where(np.isfinite(d), np.arange(w)[None, :], -1)
    last = np.maximum.accumulate(idx, axis=1)
    out = np.where(last >= 0, np.take_along_axis(d, np.maximum(last, 0), axis=1), np.nan)
    return out[:, ::-1] if reverse else out


def _skew(a: np.ndarray, sign: int) -> tuple[np.ndarray, tuple]:
    """Rows shifted so that the diagonals x - sign*y = const become columns (NaN padding)."""
    h, w = a.shape
    out = np.full((h, w + h), np.nan, np.float32)
    ys = np.arange(h)[:, None]
    xs = np.arange(w)[None, :] + (ys if sign > 0 else (h - 1 - ys))
    out[ys, xs] = a
    return out, (ys, xs)


def _neighbours(disp: np.ndarray) -> np.ndarray:
    """(8, H, W): the nearest known disparity in each of 8 directions (NaN where none)."""
    d = disp.astype(np.float32)
    rows = [_nearest_along_rows(d, False), _nearest_along_rows(d, True)]
    cols = [_nearest_along_rows(d.T, False).T, _nearest_along_rows(d.T, True).T]
    diags = []
    for sign in (1, -1):
        s, (ys, xs) = _skew(d, sign)
        st = s.T
        for rev in (False, True):
            diags.append(_nearest_along_rows(st, rev).T[ys, xs])
    return np.stack(rows + cols + diags)


def fill_holes(disp: np.ndarray, why: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate unknown disparities (after Hirschmüller 2008): an occluded pixel takes the background
    (the second lowest of the nearest known disparities in 8 directions; the lowest may run into
    another occlusion's far side), a mismatched one their median.

    Returns the filled map and the mask of filled pixels.
    """
    holes = ~np.isfinite(disp)
    if not holes.any():
        return disp, holes
    near = _neighbours(disp)[:, holes]                 # (8, n)
    count = np.isfinite(near).sum(axis=0)
    ordered = np.sort(near, axis=0)                    # NaN last
    low = ordered[np.clip(np.minimum(1, count - 1), 0, 7), np.arange(near.shape[1])]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)          # holes with no known neighbour
        med = np.nanmedian(near, axis=0)
    value = np.where(why[holes] == OCCLUDED, low, med)
    value[count == 0] = np.nan
    out = disp.copy()
    out[holes] = value
    filled = np.zeros(disp.shape, bool)
    filled[holes] = np.isfinite(value)
    return out, filled


def distinctiveness(best: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Confidence in [0, 1] from the lowest and runner-up costs: ``1 - best / runner-up``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        c = 1.0 - best / np.maximum(second, 1e-6)
    return np.clip(np.nan_to_num(c, nan=0.0, posinf=0.0, neginf=0.0), 0.0, 1.0).astype(np.float32)


def uniqueness_reject(disp: np.ndarray, best: np.ndarray, second: np.ndarray, ratio_pct: float) -> np.ndarray:
    """NaN where the runner-up is within ``ratio_pct`` percent of the best (OpenCV's uniquenessRatio)."""
    if ratio_pct <= 0:
        return disp
    out = disp.copy()
    out[second * (100.0 - ratio_pct) < best * 100.0] = np.nan
    return out


def median_known(disp: np.ndarray, size: int) -> np.ndarray:
    """A ``size`` x ``size`` median (3 or 5) of the disparities where the whole window is known;
    pixels next to unknown ones keep their value, unknown ones stay unknown."""
    valid = np.isfinite(disp)
    if size <= 1 or not valid.any():
        return disp
    full = cv2.erode(valid.astype(np.uint8), np.ones((size, size), np.uint8), borderType=cv2.BORDER_REPLICATE) > 0
    med = cv2.medianBlur(np.where(valid, disp, 0).astype(np.float32), size)
    return np.where(full, med, disp).astype(np.float32)


def finish(cost: np.ndarray, *, min_disp: int, max_disp: int, subpixel: str = "parabola",
           lr_max_diff: float = 1.0, uniqueness: float = 0.0, speckle_size: int = 0, speckle_diff: float = 1.0,
           fill: bool = False, median: int = 0, timings: dict | None = None) -> DisparityMap:
    """A disparity map from a (D, H, W) cost volume (lower is better): winners with sub-pixel
    refinement, uniqueness and left-right checks, median, speckle removal, the confidence
    (distinctiveness, 0 where rejected) and, with ``fill``, the holes interpolated."""
    timings = {} if timings is None else timings
    t = time.perf_counter()
    disp, best, second = winners(cost, min_disp, subpixel=subpixel)
    confidence = distinctiveness(best, second)
    disp = uniqueness_reject(disp, best, second, uniqueness)
    if lr_max_diff >= 0:
        disp, why = lr_check(disp, right_disparities(cost, min_disp), float(lr_max_diff))
    else:
        why = np.where(np.isfinite(disp), 0, MISMATCHED).astype(np.uint8)
    timings["select"] = time.perf_counter() - t
    t = time.perf_counter()
    disp = median_known(disp, median)
    disp = remove_speckles(disp, max_size=speckle_size, max_diff=speckle_diff)
    why = np.where(np.isfinite(disp), 0, np.where(why == 0, MISMATCHED, why)).astype(np.uint8)
    confidence = np.where(np.isfinite(disp), confidence, 0.0).astype(np.float32)
    filled = np.zeros(disp.shape, bool)
    if fill:
        disp, filled = fill_holes(disp, why)
    timings["refine"] = time.perf_counter() - t
    return DisparityMap(disp, confidence, min_disp, max_disp, filled, timings,
                        occluded=filled & (why == OCCLUDED))


def weighted_median_fill(disp: np.ndarray, filled: np.ndarray, guide: np.ndarray, *, radius: int = 9,
                         step: int = 1, sigma_colour: float = 25.0, sigma_space: float = 9.0,
                         filled_vote: float = 1.0, bin_px: float = 1.0) -> np.ndarray:
    """Re-estimate the ``filled`` pixels of ``disp`` as the bilaterally weighted median of their
    neighbourhood (the post-processing of Rhemann et al. 2011 / Hosni et al. 2013 after filling
    occlusions with the background).

    Every pixel ``q`` within ``radius`` of a filled pixel ``p`` (every ``step``-th offset) votes for its
    disparity with the weight ``exp(-|p - q|^2 / sigma_space^2 - |I(p) - I(q)|^2 / sigma_colour^2)``
    (``filled_vote`` times that for votes of other filled pixels); the median is taken over bins of
    ``bin_px`` pixels. Matched pixels are left as they are.
    """
    holes = filled & np.isfinite(disp)
    if not holes.any() or radius <= 0:
        return disp
    h, w = disp.shape
    r = int(radius)
    finite = np.isfinite(disp)
    lo = float(disp[finite].min())
    nbins = int((disp[finite].max() - lo) / bin_px) + 1
    # Padded by the radius (edge-replicated), so that a neighbour is one flat index offset away.
    bins = np.pad(np.where(finite, np.clip(np.round((disp - lo) / bin_px), 0, nbins - 1), 0).astype(np.int32), r,
                  mode="edge").ravel()
    vote = np.pad(np.where(finite, np.where(filled, np.float32(filled_vote), np.float32(1.0)), np.float32(0.0)),
                  r, mode="edge").ravel()
    g = np.asarray(guide, np.float32)
    g = g[..., None] if g.ndim == 2 else g
    g = np.pad(g, ((r, r), (r, r), (0, 0)), mode="edge")
    wp = w + 2 * r
    g = g.reshape(-1, g.shape[2])
    ys, xs = np.nonzero(holes)
    n = ys.size
    centre = (ys + r) * wp + (xs + r)
    gc = g[centre]
    base = np.arange(n, dtype=np.int32) * np.int32(nbins)
    inv_c = np.float32(-1.0 / sigma_colour ** 2)
    offsets = [(dy, dx) for dy in range(-r, r + 1, step) for dx in range(-r, r + 1, step)]
    hist = np.zeros(n * nbins, np.float64)
    per_batch = max(1, 4_000_000 // n)
    for i in range(0, len(offsets), per_batch):
        idx, wts = [], []
        for dy, dx in offsets[i:i + per_batch]:
            q = centre + (dy * wp + dx)
            diff = g[q] - gc
            wgt = np.exp(np.einsum("ij,ij->i", diff, diff) * inv_c)
            wgt *= vote[q] * np.float32(np.exp(-(dy * dy + dx * dx) / sigma_space ** 2))
            idx.append(base + bins[q])
            wts.append(wgt)
        hist += np.bincount(np.concatenate(idx), weights=np.concatenate(wts), minlength=n * nbins)
    cum = hist.reshape(n, nbins).cumsum(axis=1)
    k = np.argmax(cum >= 0.5 * cum[:, -1:], axis=1)
    out = disp.copy()
    out[ys, xs] = (lo + k * bin_px).astype(np.float32)
    return out

