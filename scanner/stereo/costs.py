"""Matching costs of a rectified pair, as cost volumes of shape (D, H, W).

``cost[k, y, x]`` is the cost of matching left pixel ``(y, x)`` with right pixel
``(y, x - (min_disp + k))``; where that pixel is outside the right image its
column is clamped to the border (the cost of a border match, rather than an
arbitrary constant that would bias the winner). Lower is better for every cost,
including NCC, which is given as ``1 - NCC``.

Costs:

* ``sad`` / ``ssd``: absolute / squared grey-level differences summed over a
  window (the seeds' window methods; they fail under gain differences, on
  untextured surfaces and near depth edges);
* ``ncc``: zero-mean normalised cross-correlation over a window (gain and
  offset invariant; it still blurs depth edges by the window's size);
* ``census``: Hamming distance between census signatures (Zabih & Woodfill
  1994): each pixel's bits say which neighbours in a window are darker than
  it; invariant to any monotonic change of brightness, robust at depth edges;
* ``census+grad``: census plus a truncated absolute difference of horizontal
  gradients, for the fine localisation that census alone lacks.

Volumes are level-major, (D, H, W): every operation of the matchers along the disparity
axis (neighbouring levels, the minimum over levels) then runs over contiguous image planes,
several times faster in numpy than along a short last axis.

Everything is whole-array numpy (one pass per census bit and per disparity
level; ``numpy.bitwise_count`` for the Hamming distances): a JIT compiler
would be faster per pixel but costs more at start-up than the whole cost
volume of a Middlebury pair (see :mod:`scanner.stereo.sgm`).
"""

from __future__ import annotations

import numpy as np

from calibration.errors import ScannerError

COSTS = ("sad", "ssd", "ncc", "census", "census+grad")


def census_transform(image: np.ndarray, window: tuple[int, int] = (7, 9)) -> np.ndarray:
    """(H, W) uint64 census signatures over a ``window`` (height, width; odd; at most 64 neighbours).

    Bit set: the neighbour is darker than the centre. Neighbours outside the image are
    clamped to the border.
    """
    wh, ww = window
    if wh % 2 == 0 or ww % 2 == 0 or wh * ww - 1 > 64:
        raise ScannerError(f"the census window must be odd-sized with at most 65 pixels, got {wh}x{ww}")
    hh, hw = wh // 2, ww // 2
    h, w = image.shape
    p = np.pad(image, ((hh, hh), (hw, hw)), mode="edge")
    out = np.zeros((h, w), np.uint64)
    one = np.uint64(1)
    for dy in range(-hh, hh + 1):
        for dx in range(-hw, hw + 1):
            if dy == 0 and dx == 0:
                continue
            out <<= one
            out |= (p[hh + dy:hh + dy + h, hw + dx:hw + dx + w] < image).astype(np.uint64)
    return out


def _levels(min_disp: int, levels: int, width: int):
    """For each level: its disparity and the column ranges of valid left / right pixels."""
    for k in range(levels):
        d = min_disp + k
        x0, x1 = max(d, 0), min(width, width + d)       # left columns whose match is inside the image
        yield k, d, x0, x1


def _volume(left_term, right_term, combine, shape, levels, min_disp, dtype):
    """A cost volume from per-level pixel costs ``combine(left[:, a:b], right[:, a-d:b-d])``;
    outside the image the right column is clamped to the border."""
    h, w = shape
    out = np.empty((levels, h, w), dtype)
    for k, d, x0, x1 in _levels(min_disp, levels, w):
        if x1 > x0:
            out[k, :, x0:x1] = combine(left_term[:, x0:x1], right_term[:, x0 - d:x1 - d])
        if x0 > 0:       # right column would be < 0: clamp to column 0
            out[k, :, :x0] = combine(left_term[:, :x0], right_term[:, :1])
        if x1 < w:       # right column would be >= w: clamp to the last column
            out[k, :, x1:] = combine(left_term[:, x1:], right_term[:, -1:])
    return out


def hamming_volume(left: np.ndarray, right: np.ndarray, min_disp: int, levels: int) -> np.ndarray:
    """(D, H, W) uint8 Hamming distances between left and right census signatures."""
    return _volume(left, right, lambda a, b: np.bitwise_count(a ^ b), left.shape, levels, min_disp, np.uint8)


def horizontal_gradient(image: np.ndarray) -> np.ndarray:
    g = np.zeros_like(image, dtype=np.float32)
    g[:, 1:-1] = 0.5 * (image[:, 2:] - image[:, :-2])
    return g


def census_grad_volume(left: np.ndarray, right: np.ndarray, min_disp: int, levels: int, *,
                       window: tuple[int, int] = (7, 9), grad_weight: float = 0.25,
                       grad_truncate: float = 16.0) -> np.ndarray:
    """(D, H, W) uint8: census Hamming distance + ``grad_weight`` x min(|gradient difference|, ``grad_truncate``)."""
    cl, cr = census_transform(left, window), census_transform(right, window)
    gl, gr = horizontal_gradient(left), horizontal_gradient(right)
    scale = np.float32(grad_weight)
    trunc = np.float32(grad_truncate)

    def combine(a, b):
        (ca, ga), (cb, gb) = a, b
        g = np.minimum(np.abs(ga - gb), trunc) * scale
        return np.minimum(np.bitwise_count(ca ^ cb) + g + np.float32(0.5), 255).astype(np.uint8)

    return _volume(_Pair(cl, gl), _Pair(cr, gr), combine, left.shape, levels, min_disp, np.uint8)


class _Pair:
    """Two images sliced together (for costs made of two terms)."""

    def __init__(self, a: np.ndarray, b: np.ndarray) -> None:
        self.a, self.b = a, b

    def __getitem__(self, key):
        return self.a[key], self.b[key]


def box_sum(volume: np.ndarray, half_h: int, half_w: int) -> np.ndarray:
    """Sum of ``volume`` ([D,] H, W) over a (2 half_h + 1) x (2 half_w + 1) window of its last two axes
    (edge-clamped)."""
    v = volume.astype(np.float64)
    pad = ((0, 0),) * (v.ndim - 2) + ((half_h, half_h), (half_w, half_w))
    p = np.pad(v, pad, mode="edge")
    ii = np.zeros(p.shape[:-2] + (p.shape[-2] + 1, p.shape[-1] + 1), np.float64)
    ii[..., 1:, 1:] = p.cumsum(-2).cumsum(-1)
    h, w = v.shape[-2:]
    a, b = 2 * half_h + 1, 2 * half_w + 1
    return (ii[..., a:a + h, b:b + w] - ii[..., :h, b:b + w] - ii[..., a:a + h, :w] + ii[..., :h, :w]).astype(np.float32)


def shifted_right(right: np.ndarray, min_disp: int, levels: int) -> np.ndarray:
    """(D, H, W): ``out[k, y, x] = right[y, clamp(x - min_disp - k)]``."""
    w = right.shape[1]
    cols = np.clip(np.arange(w)[None, :] - min_disp - np.arange(levels)[:, None], 0, w - 1)
    return np.ascontiguousarray(right[:, cols].transpose(1, 0, 2))


def cost_volume(left: np.ndarray, right: np.ndarray, *, cost: str, min_disp: int, levels: int,
                window: tuple[int, int] = (5, 5), census_window: tuple[int, int] = (7, 9),
                grad_weight: float = 0.25) -> np.ndarray:
    """The (D, H, W) cost volume of grey float32 images ``left``, ``right``.

    ``window`` (height, width, odd) is the aggregation window of ``sad``, ``ssd``, ``ncc`` and
    ``census`` when used for block matching (see :func:`aggregate_window`); ``census_window``
    the census signature's. Census costs are uint8 per pixel (not window-summed); the others
    are float32 window sums.
    """
    if cost not in COSTS:
        raise ScannerError(f"unknown matching cost {cost!r}; valid costs: {', '.join(COSTS)}")
    if cost == "census":
        return hamming_volume(census_transform(left, census_window), census_transform(right, census_window),
                              min_disp, levels)
    if cost == "census+grad":
        return census_grad_volume(left, right, min_disp, levels, window=census_window, grad_weight=grad_weight)
    wh, ww = window
    if wh % 2 == 0 or ww % 2 == 0 or wh < 1 or ww < 1:
        raise ScannerError(f"the matching window must have odd sides, got {wh}x{ww}")
    hh, hw = wh // 2, ww // 2
    rs = shifted_right(right, min_disp, levels)
    if cost == "sad":
        return box_sum(np.abs(left[None] - rs), hh, hw)
    if cost == "ssd":
        return box_sum(np.square(left[None] - rs), hh, hw)
    n = float(wh * ww)
    ml = box_sum(left, hh, hw) / n
    vl = np.maximum(box_sum(left * left, hh, hw) / n - ml * ml, 0.0)
    mr = box_sum(rs, hh, hw) / n
    vr = np.maximum(box_sum(rs * rs, hh, hw) / n - mr * mr, 0.0)
    cov = box_sum(left[None] * rs, hh, hw) / n - ml[None] * mr
    denom = np.sqrt(vl[None] * vr) + 1e-3
    return (1.0 - cov / denom).astype(np.float32)
