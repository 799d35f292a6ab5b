"""Semi-global matching (Hirschmüller 2005, 2008): the default matcher.

A census (or census + gradient) cost volume is aggregated along 8 or 16
directions; each direction's path cost follows the recurrence

    L(p, d) = C(p, d) + min(L(p-r, d), L(p-r, d±1) + P1, min_k L(p-r, k) + P2) - min_k L(p-r, k)

which approximates a 2D smoothness prior (small disparity steps cost ``P1``,
larger ones ``P2``; ``P2`` shrinks across intensity edges, where depth edges
are likely). The sum over directions is searched for its minimum with
sub-pixel refinement; the right view's disparities come from the same volume
and a left-right check rejects occlusions and mismatches; small disconnected
speckles are removed; a per-pixel confidence comes from the distinctiveness of
the minimum; then holes are filled (occlusions with the background, mismatches
with their neighbours' median) and marked ``filled``, with confidence 0.

The aggregation is a sequential recurrence along each path, over an H x W x D
volume: numpy cannot vectorise it without one Python step per pixel column,
and OpenCV exposes only its own fixed pipeline (StereoSGBM). It is written
with numba (``cache=True``, compiled once into the on-disk cache, so a new
process loads it in milliseconds; ``parallel=True`` spreads independent path
lines over the cores).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from calibration.errors import ScannerError
from scanner.stereo import refine
from scanner.stereo.costs import cost_volume
from scanner.stereo.disparity import DisparityMap, check_pair, check_range

#: (dy, dx) steps of the paths: 8 directions, and 8 more at the knight's-move angles.
DIRECTIONS_8 = ((0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1))
DIRECTIONS_16 = DIRECTIONS_8 + ((1, 2), (2, 1), (2, -1), (1, -2), (-1, 2), (-2, 1), (-2, -1), (-1, -2))


@dataclass(frozen=True)
class SGMOptions:
    """Options of :func:`match`.

    Attributes
    ----------
    cost : {"census", "census+grad"}
        Pixel cost (:mod:`scanner.stereo.costs`).
    census_window : (int, int)
        Height and width of the census window (odd, at most 64 neighbours).
    directions : {8, 16}
    p1, p2 : float
        Penalties of a one-level and of a larger disparity step, in cost units.
    p2_edge : float
        Grey-level step at which ``P2`` is halved (``P2 / (1 + |dI| / p2_edge)``, never below
        ``P1 + 1``); 0 keeps ``P2`` constant.
    subpixel : {"parabola", "equiangular", "none"}
    lr_max_diff : float
        Left-right check tolerance in pixels; negative disables the check.
    uniqueness : float
        Reject pixels whose runner-up cost is within this percentage of the best (0: off).
    speckle_size, speckle_diff : int, float
        Remove connected regions of fewer than ``speckle_size`` pixels (within ``speckle_diff``
        pixels of each other); 0 disables.
    fill : bool
        Interpolate the rejected pixels (marked ``filled``, confidence 0).
    median : int
        Size of a median filter applied to the matched disparities before filling (0 or 1: none).
    """

    cost: str = "census+grad"
    census_window: tuple[int, int] = (7, 9)
    directions: int = 8
    p1: float = 8.0
    p2: float = 96.0
    p2_edge: float = 8.0
    subpixel: str = "equiangular"
    lr_max_diff: float = 1.0
    uniqueness: float = 0.0
    speckle_size: int = 100
    speckle_diff: float = 1.0
    fill: bool = True
    median: int = 3

    def __post_init__(self) -> None:
        if self.directions not in (8, 16):
            raise ValueError(f"directions must be 8 or 16, got {self.directions}")
        if self.subpixel not in ("parabola", "equiangular", "none"):
            raise ValueError(f"subpixel must be parabola, equiangular or none, got {self.subpixel!r}")
        if not 0 <= self.p1 < self.p2:
            raise ValueError(f"need 0 <= p1 < p2, got p1={self.p1}, p2={self.p2}")
        if self.cost not in ("census", "census+grad"):
            raise ValueError(f"the sgm cost must be census or census+grad, got {self.cost!r}")


def _step(prev: np.ndarray, cost: np.ndarray, p1: int, p2: np.ndarray) -> np.ndarray:
    """One step of the path recurrence for a whole front of pixels: (..., D) int16 path costs from the
    previous pixels' ``prev``, the pixels' ``cost`` and their ``P2`` (...,)."""
    m = prev.min(axis=-1, keepdims=True)
    t = prev + np.int16(p1)
    a = prev.copy()
    np.minimum(a[..., 1:], t[..., :-1], out=a[..., 1:])
    np.minimum(a[..., :-1], t[..., 1:], out=a[..., :-1])
    np.add(m, p2[..., None], out=t[..., :1])
    np.minimum(a, t[..., :1], out=a)
    a -= m
    a += cost
    return a


def _p2(image: np.ndarray, previous: np.ndarray, p1: int, p2: int, p2_edge: float) -> np.ndarray:
    """P2 between pixels and their predecessors on the path (int16), smaller across intensity edges."""
    if p2_edge <= 0:
        return np.full(image.shape, p2, np.int16)
    v = p2 / (1.0 + np.abs(image - previous) / np.float32(p2_edge))
    return np.maximum(v, p1 + 1).astype(np.int16)


def _shift(a: np.ndarray, dx: int, fill: float) -> np.ndarray:
    """``out[..., x, :] = a[..., x - dx, :]`` along the second-last axis, ``fill`` where that is outside."""
    if dx == 0:
        return a
    out = np.empty_like(a)
    if dx > 0:
        out[..., dx:, :] = a[..., :-dx, :]
        out[..., :dx, :] = fill
    else:
        out[..., :dx, :] = a[..., -dx:, :]
        out[..., dx:, :] = fill
    return out


def _vertical_fronts(cost, total, image, p1, p2, p2_edge):
    """The six paths with a vertical component (down and up; straight, from the left, from the right),
    one image row at a time for all columns and levels together."""
    h, w, n = cost.shape
    prev = np.zeros((2, 3, w, n), np.int16)
    dxs = (0, 1, -1)
    img = image
    for i in range(h):
        rows = (i, h - 1 - i)
        steps = (1, -1)
        shifted = np.empty_like(prev)
        p2s = np.empty((2, 3, w), np.int16)
        for s, (y, sy) in enumerate(zip(rows, steps)):
            yp = y - sy
            for q, dx in enumerate(dxs):
                shifted[s, q] = _shift(prev[s, q][None], dx, 0)[0]
                if i == 0:
                    p2s[s, q] = p2
                else:
                    prev_img = _shift(img[yp][None, :, None], dx, 0)[0, :, 0]
                    p2s[s, q] = _p2(img[y], prev_img, p1, p2, p2_edge)
        if i == 0:
            shifted[:] = 0
        else:
            shifted[:, 1, 0] = 0        # a path entering the image at its left or right edge starts afresh
            shifted[:, 2, -1] = 0
        c = cost[list(rows)].astype(np.int16)[:, None]
        prev = _step(shifted, c, p1, p2s)
        total[rows[0]] += prev[0, 0] + prev[0, 1] + prev[0, 2]
        total[rows[1]] += prev[1, 0] + prev[1, 1] + prev[1, 2]


def _horizontal_fronts(cost, total, image, p1, p2, p2_edge):
    """The two horizontal paths (from the left and from the right), one column at a time for all rows."""
    h, w, n = cost.shape
    prev = np.zeros((h, 2, n), np.int16)
    for j in range(w):
        cols = [j, w - 1 - j]
        c = cost[:, cols].astype(np.int16)
        if j == 0:
            prev = c
            p2s = None
        else:
            p2s = np.stack([_p2(image[:, j], image[:, j - 1], p1, p2, p2_edge),
                            _p2(image[:, w - 1 - j], image[:, w - j], p1, p2, p2_edge)], axis=1)
            prev = _step(prev, c, p1, p2s)
        total[:, cols[0]] += prev[:, 0]
        total[:, cols[1]] += prev[:, 1]


def _knight_front(cost, total, image, dy, dx, p1, p2, p2_edge):
    """One of the 16-direction set's steeper paths (|dy| = 2 or |dx| = 2), row by row."""
    h, w, n = cost.shape
    ady = abs(dy)
    hist = [np.zeros((w, n), np.int16) for _ in range(ady)]
    order = range(h) if dy > 0 else range(h - 1, -1, -1)
    for i, y in enumerate(order):
        c = cost[y].astype(np.int16)
        if i < ady:
            cur = c
        else:
            prev = _shift(hist[0][None], dx, 0)[0]
            yp = y - dy
            prev_img = _shift(image[yp][None, :, None], dx, 0)[0, :, 0]
            cur = _step(prev, c, p1, _p2(image[y], prev_img, p1, p2, p2_edge))
            if dx > 0:
                cur[:dx] = c[:dx]
            else:
                cur[dx:] = c[dx:]
        total[y] += cur
        hist = hist[1:] + [cur]


def aggregate(cost: np.ndarray, image: np.ndarray, *, p1: float, p2: float, p2_edge: float = 0.0,
              directions: int = 8) -> np.ndarray:
    """The sum over 8 or 16 directions of the path costs of an (H, W, D) cost volume, (H, W, D) int16.

    Costs must be integers in 0..255 and ``p2`` at most 255 (so 16 paths fit in int16).
    """
    if cost.dtype != np.uint8:
        raise ValueError("aggregate takes uint8 costs")
    if not 0 <= p1 < p2 <= 255:
        raise ValueError(f"need 0 <= p1 < p2 <= 255, got {p1}, {p2}")
    img = np.ascontiguousarray(image, dtype=np.float32)
    total = np.zeros(cost.shape, np.int16)
    ip1, ip2 = int(round(p1)), int(round(p2))
    _horizontal_fronts(cost, total, img, ip1, ip2, p2_edge)
    _vertical_fronts(cost, total, img, ip1, ip2, p2_edge)
    if directions == 16:
        for dy, dx in DIRECTIONS_16[8:]:
            _knight_front(cost, total, img, dy, dx, ip1, ip2, p2_edge)
    return total


def match(left: np.ndarray, right: np.ndarray, *, min_disp: int = 0, max_disp: int = 64,
          options: SGMOptions = SGMOptions()) -> DisparityMap:
    """Semi-global matching of a rectified pair (left reference).

    Parameters
    ----------
    left, right : (H, W) or (H, W, 3) arrays
        The rectified pair.
    min_disp, max_disp : int
        Disparity search range (``max_disp`` exclusive).
    options : SGMOptions
    """
    a, b = check_pair(left, right)
    min_disp, max_disp = check_range(min_disp, max_disp, a.shape[1])
    if not isinstance(options, SGMOptions):
        raise ScannerError("sgm options must be SGMOptions")
    timings: dict[str, float] = {}
    t = time.perf_counter()
    cost = cost_volume(a, b, cost=options.cost, min_disp=min_disp, levels=max_disp - min_disp,
                       census_window=options.census_window)
    timings["cost"] = time.perf_counter() - t
    t = time.perf_counter()
    total = aggregate(cost, a, p1=options.p1, p2=options.p2, p2_edge=options.p2_edge,
                      directions=options.directions)
    timings["aggregate"] = time.perf_counter() - t
    return refine.finish(total, min_disp=min_disp, max_disp=max_disp, subpixel=options.subpixel,
                         lr_max_diff=options.lr_max_diff, uniqueness=options.uniqueness,
                         speckle_size=options.speckle_size, speckle_diff=options.speckle_diff,
                         fill=options.fill, median=options.median, timings=timings)
