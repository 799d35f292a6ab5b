"""Slanted-plane refinement of a disparity map: colour segments, a robust plane each, holes and outliers replaced.

SGM's smoothness prior favours fronto-parallel surfaces, and its hole filling (background or
median of the neighbours along 8 rays) is fronto-parallel too, so on large weakly textured
slanted planes -- walls, floors, the roofs of Middlebury's Teddy -- the filled disparities are
steps, not slopes. The classic remedy (Tao et al. 2001, Klaus et al. 2006, Bleyer et al. 2010):

1. segment the left image into regions of one colour (:func:`segment`), assuming a region is
   one plane;
2. fit a plane ``d = a + b x + c y`` to each region's matched, left-right consistent disparities
   by iteratively reweighted least squares (Tukey weights, started from the region's median, so
   that a minority of wrong matches does not tilt it; :func:`fit_planes`);
3. where the fit is trustworthy (enough inliers, and most of the region's matches inliers),
   replace the region's filled pixels, and matches far from the plane, by the plane's disparity
   (:func:`refine_with_planes`).

A region spanning two surfaces fails step 3's test; the regions are segmented at two scales
(superpixels and their colour merge), and a pixel takes the large region's plane where it
passes, else its superpixel's.

Segmentation: opencv-python-headless has no ximgproc (SLIC, graph segmentation) and
scikit-image is not a dependency (its import alone costs about as much as the whole plane step),
so superpixels are OpenCV's marker watershed from a regular grid of seeds (compact regions that
snap to colour edges, a few milliseconds), merged Felzenszwalb-style on their adjacency graph by
mean-colour difference (a union-find over a few thousand edges). The plane fits are per-region
sums (``np.bincount``) and a batched 3 x 3 solve, so the whole step is tens of milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class PlaneOptions:
    """Options of :func:`refine_with_planes`.

    Attributes
    ----------
    cell_px : int
        Superpixel seed spacing.
    merge_colour : float
        Merge adjacent regions whose mean colours differ by less than this (grey levels, RGB distance),
        smallest differences first; 0 keeps the superpixels only.
    min_inliers : int
        Fewest matched pixels within ``inlier_px`` of a region's plane for the plane to be used.
    min_inlier_share : float
        Least share of a region's matched pixels that must be inliers.
    inlier_px : float
        Tukey's cut-off of the last reweighting, and the inlier tolerance, in pixels.
    outlier_px : float
        Matched pixels farther than this from an accepted plane are replaced too (0: only filled ones).
    occlusion_slack_px : float
        An occluded pixel (seen by the left view only, so behind its occluder) takes its region's plane
        only where the plane lies at most this far in front of the background it was filled with: a
        region that reaches across the occluding edge has the occluder's plane, which would pull
        the occluded pixels forwards; negative leaves occluded pixels to the background fill.
    fit_stride : int
        Fit to every ``fit_stride``-th matched pixel in each direction (faster; counts scaled back).
    """

    cell_px: int = 14
    merge_colour: float = 14.0
    min_inliers: int = 30
    min_inlier_share: float = 0.6
    inlier_px: float = 1.0
    outlier_px: float = 0.0
    occlusion_slack_px: float = 1.0
    fit_stride: int = 1


def _superpixels(image: np.ndarray, cell_px: int) -> np.ndarray:
    """(H, W) int32 labels 0..n-1: marker watershed from a grid of seeds ``cell_px`` apart."""
    h, w = image.shape[:2]
    markers = np.zeros((h, w), np.int32)
    ys = np.arange(cell_px // 2, h, cell_px)
    xs = np.arange(cell_px // 2, w, cell_px)
    gy, gx = np.meshgrid(ys, xs, indexing="ij")
    markers[gy, gx] = np.arange(1, gy.size + 1, dtype=np.int32).reshape(gy.shape)
    cv2.watershed(image, markers)
    # Watershed lines (-1) take a neighbour's label.
    for _ in range(2):
        lines = markers < 1
        if not lines.any():
            break
        pad = np.pad(markers, 1, mode="edge")
        near = np.maximum.reduce([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])
        markers[lines] = near[lines]
    markers[markers < 1] = 1
    return markers - 1                           # every seed keeps at least its own pixel: labels 0..n-1


def _find(parent: list[int], i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def _merge(labels: np.ndarray, image: np.ndarray, max_diff: float) -> np.ndarray:
    """Merge adjacent regions by mean colour (smallest differences first, means updated as they merge)."""
    n = int(labels.max()) + 1
    flat = labels.ravel()
    count = np.bincount(flat, minlength=n).astype(np.float64)
    img = image.reshape(-1, image.shape[2]).astype(np.float64)
    sums = np.stack([np.bincount(flat, img[:, k], minlength=n) for k in range(img.shape[1])], axis=1)
    codes = []
    for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1], labels[1:])):
        edge = a != b
        lo, hi = np.minimum(a[edge], b[edge]).astype(np.int64), np.maximum(a[edge], b[edge]).astype(np.int64)
        codes.append(lo * n + hi)
    codes = np.unique(np.concatenate(codes))
    pairs = np.stack([codes // n, codes % n], axis=1)
    means = sums / np.maximum(count, 1)[:, None]
    diff = np.linalg.norm(means[pairs[:, 0]] - means[pairs[:, 1]], axis=1)
    order = np.argsort(diff)
    parent = list(range(n))
    sums_l = sums.tolist()
    count_l = count.tolist()
    for e in order[diff[order] < max_diff]:
        a, b = _find(parent, int(pairs[e, 0])), _find(parent, int(pairs[e, 1]))
        if a == b:
            continue
        ca, cb = count_l[a], count_l[b]
        d = sum((sa / ca - sb / cb) ** 2 for sa, sb in zip(sums_l[a], sums_l[b])) ** 0.5
        if d >= max_diff:
            continue
        parent[b] = a
        sums_l[a] = [sa + sb for sa, sb in zip(sums_l[a], sums_l[b])]
        count_l[a] = ca + cb
    roots = np.array([_find(parent, i) for i in range(n)])
    _, merged = np.unique(roots, return_inverse=True)
    return merged[labels].astype(np.int32)


def segment(image: np.ndarray, *, cell_px: int = 14, merge_colour: float = 14.0) -> tuple[np.ndarray, np.ndarray]:
    """Superpixels and their colour merge of an (H, W, 3) or (H, W) image: two (H, W) int32 label maps."""
    img = np.asarray(image, np.float32)
    img = np.repeat(img[..., None], 3, axis=2) if img.ndim == 2 else img[..., :3]
    img8 = np.clip(np.round(img), 0, 255).astype(np.uint8)
    img8 = cv2.GaussianBlur(img8, (0, 0), 1.0)
    sp = _superpixels(img8, max(2, int(cell_px)))
    merged = _merge(sp, img8, merge_colour) if merge_colour > 0 else sp
    return sp, merged


def fit_planes(disp: np.ndarray, support: np.ndarray, labels: np.ndarray, *, inlier_px: float = 1.0,
               iterations: int = 4, stride: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A robust plane per region through the ``support`` pixels' disparities.

    Every ``stride``-th support pixel in each direction takes part (a plane needs far fewer than a
    region has; counts are scaled back to all pixels).
    Returns ``planes`` (n, 3): ``a, b, c`` of ``d = a + b x + c y`` (NaN for regions without support),
    the number of support pixels within ``inlier_px`` of each plane, and the number of support pixels.
    """
    n = int(labels.max()) + 1
    sub = np.zeros(support.shape, bool)
    sub[::stride, ::stride] = support[::stride, ::stride]
    ys, xs = np.nonzero(sub)
    planes = np.full((n, 3), np.nan)
    if ys.size == 0:
        return planes, np.zeros(n), np.zeros(n)
    lab = labels[ys, xs]
    d = disp[ys, xs].astype(np.float64)
    # Sorted by region, then disparity: the regions are runs, their medians the runs' middles.
    span = float(d.max() - d.min()) + 1.0
    order = np.argsort(lab * span + (d - d.min()))               # one float key: much faster than lexsort
    lab, d = lab[order], d[order]
    xs, ys = xs[order].astype(np.float64), ys[order].astype(np.float64)
    present, starts, counts = np.unique(lab, return_index=True, return_counts=True)
    run = np.repeat(np.arange(present.size), counts)           # pixel -> index of its region among those present
    median = d[starts + (counts - 1) // 2]
    mx = np.add.reduceat(xs, starts) / counts
    my = np.add.reduceat(ys, starts) / counts
    x, y = xs - mx[run], ys - my[run]
    # Per pixel: the terms of the normal equations of d = a + b x + c y (coordinates about the centroid).
    terms = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y, d, x * d, y * d])
    coef = np.stack([median, np.zeros_like(median), np.zeros_like(median)], axis=1)
    cutoffs = np.geomspace(4.0 * inlier_px, inlier_px, iterations) if iterations > 1 else [inlier_px]
    ridge = 0.025                              # a slight pull of thin regions' slopes towards 0
    m = np.empty((present.size, 3, 3))
    for t in cutoffs:
        c = coef[run]
        r = d - (c[:, 0] + c[:, 1] * x + c[:, 2] * y)
        u = np.clip(1.0 - (r / t) ** 2, 0.0, None)
        s = np.add.reduceat(terms * (u * u), starts, axis=1)
        m[:, 0, 0], m[:, 0, 1], m[:, 0, 2] = s[0], s[1], s[2]
        m[:, 1, 0], m[:, 1, 1], m[:, 1, 2] = s[1], s[3] + ridge * s[0], s[4]
        m[:, 2, 0], m[:, 2, 1], m[:, 2, 2] = s[2], s[4], s[5] + ridge * s[0]
        ok = s[0] > 3.0
        if ok.any():
            coef[ok] = np.linalg.solve(m[ok], s[6:9, ok].T[..., None])[..., 0]
    c = coef[run]
    r = d - (c[:, 0] + c[:, 1] * x + c[:, 2] * y)
    scale = float(stride * stride)
    inliers = np.zeros(n)
    inliers[present] = np.add.reduceat((np.abs(r) <= inlier_px).astype(np.float64), starts) * scale
    total = np.zeros(n)
    total[present] = counts * scale
    planes[present, 1], planes[present, 2] = coef[:, 1], coef[:, 2]
    planes[present, 0] = coef[:, 0] - coef[:, 1] * mx - coef[:, 2] * my
    return planes, inliers, total


def _plane_at(planes: np.ndarray, labels: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    p = planes[labels[ys, xs]]
    return (p[:, 0] + p[:, 1] * xs + p[:, 2] * ys).astype(np.float32)


def refine_with_planes(disp: np.ndarray, filled: np.ndarray, image: np.ndarray, *, min_disp: float, max_disp: float,
                       occluded: np.ndarray | None = None,
                       options: PlaneOptions = PlaneOptions()) -> tuple[np.ndarray, np.ndarray]:
    """Replace ``filled`` pixels (and, with ``options.outlier_px``, far-off matches) by their colour
    region's robust plane where that plane is trustworthy (see the module docstring).

    ``occluded``: the filled pixels that are occlusions (see ``PlaneOptions.occlusion_slack_px``).
    Returns the refined map and the mask of replaced pixels.
    """
    support = np.isfinite(disp) & ~filled
    candidates = filled | support if options.outlier_px > 0 else filled.copy()
    ys, xs = np.nonzero(candidates)
    value = np.full(ys.size, np.nan, np.float32)
    levels = segment(image, cell_px=options.cell_px, merge_colour=options.merge_colour)
    for labels in levels[::-1]:                  # the merged regions first, superpixels where they fail
        planes, inliers, total = fit_planes(disp, support, labels, inlier_px=options.inlier_px,
                                             stride=options.fit_stride)
        good = (inliers >= options.min_inliers) & (inliers >= options.min_inlier_share * np.maximum(total, 1))
        planes[~good] = np.nan
        todo = ~np.isfinite(value)
        value[todo] = _plane_at(planes, labels, ys[todo], xs[todo])
    result = np.full(disp.shape, np.nan, np.float32)
    result[ys, xs] = value
    ok = np.isfinite(result)
    replace = ok & filled
    if occluded is not None and options.occlusion_slack_px >= 0:
        replace &= ~occluded | (result <= disp + options.occlusion_slack_px)
    elif occluded is not None:
        replace &= ~occluded
    if options.outlier_px > 0:
        replace |= ok & support & (np.abs(disp - result) > options.outlier_px)
    out = disp.copy()
    out[replace] = np.clip(result[replace], min_disp, max_disp - 1)
    return out.astype(np.float32), replace
