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
with their neighbours' median), marked ``filled``, with confidence 0, and
re-estimated: first by the robust plane of their colour region where one fits
the region's matches (:mod:`scanner.stereo.planes`; the fill is fronto-parallel,
many surfaces are slanted), the rest as the colour-weighted median of their
neighbourhood (Rhemann et al. 2011, Hosni et al. 2013), which puts the filled
disparities' edges on the image's colour edges. The left image's colour guides
both when the pair is given in colour.

The aggregation is a sequential recurrence along each path, but every pixel of
a path *front* (a whole image row for the six paths with a vertical
component, a whole column for the two horizontal ones) is independent of the
others, so numpy advances a front of W x D (or H x D) int16 costs per step with
a handful of array operations (about 4 ms per step for 450 x 64 here). A numba
kernel would run the same loops ~2x faster, but numba's start-up (import plus
first call of cached code: 0.6-0.8 s of CPU, measured on this machine) costs
more than StereoSGBM's whole run on a Middlebury pair, and the benchmark
compares whole processes; OpenCV exposes only its own fixed SGBM pipeline.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields

import numpy as np

from calibration.errors import ScannerError
from scanner.stereo import planes, refine
from scanner.stereo.costs import cost_volume
from scanner.stereo.disparity import DisparityMap, check_pair, check_range

#: (dy, dx) steps of the paths: 8 directions, and 8 more at the knight's-move angles.
DIRECTIONS_8 = ((0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1))
DIRECTIONS_16 = DIRECTIONS_8 + ((1, 2), (2, 1), (2, -1), (1, -2), (-1, 2), (-2, 1), (-2, -1), (-1, -2))


@dataclass(frozen=True)
class SGMOptions:
    """Options of :func:`match`; the defaults are the tuned ones (``benchmarks/stereo.py --tune``: a
    coordinate descent on synthetic pairs and Tsukuba, never on Venus or Teddy).

    Attributes
    ----------
    cost : {"census", "census+grad"}
        Pixel cost (:mod:`scanner.stereo.costs`).
    census_window : (int, int)
        Height and width of the census window (odd, at most 64 neighbours).
    grad_weight : float
        Weight of the gradient term of ``census+grad`` (cost units per grey level).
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
    wm_radius, wm_step, wm_sigma, wm_space : int, int, float, float
        The filled pixels re-estimated as the weighted median of the disparities within ``wm_radius``
        (every ``wm_step``-th pixel), weighted by colour similarity (``wm_sigma`` grey levels) and
        distance (``wm_space`` pixels) to the filled pixel (:func:`scanner.stereo.refine.weighted_median_fill`);
        ``wm_radius`` 0 keeps the plain background / median fill. Chosen on the tuning data
        (mean bad-2.0 2.65% -> 2.50%, Tsukuba 3.63% -> 2.93%), the values those papers use.
    planes : bool
        Before the weighted median, replace the filled pixels by the robust plane of their colour
        region where that plane is trustworthy (:mod:`scanner.stereo.planes`); the weighted median
        then re-estimates the filled pixels no plane took. Needs ``fill``.
    plane_cell_px, plane_merge_colour, plane_min_inliers, plane_min_inlier_share, plane_inlier_px, plane_occlusion_slack_px
        :class:`scanner.stereo.planes.PlaneOptions` (without the ``plane_`` prefix). Chosen on the tuning
        data with the piecewise-planar scenes (``benchmarks/stereo_data.py``): mean bad-2.0 of 16 planar
        scenes 11.05% -> 6.48%, three older synthetic pairs 2.35% -> 2.18%, Tsukuba 2.93% -> 2.90%.
    """

    cost: str = "census+grad"
    census_window: tuple[int, int] = (5, 7)
    grad_weight: float = 0.25
    directions: int = 8
    p1: float = 16.0
    p2: float = 96.0
    p2_edge: float = 4.0
    subpixel: str = "parabola"
    lr_max_diff: float = 1.0
    uniqueness: float = 0.0
    speckle_size: int = 50
    speckle_diff: float = 1.0
    fill: bool = True
    median: int = 3
    wm_radius: int = 9
    wm_step: int = 3
    wm_sigma: float = 25.0
    wm_space: float = 9.0
    planes: bool = True
    plane_cell_px: int = 14
    plane_merge_colour: float = 14.0
    plane_min_inliers: int = 60
    plane_min_inlier_share: float = 0.4
    plane_inlier_px: float = 2.0
    plane_occlusion_slack_px: float = 1.0

    def __post_init__(self) -> None:
        if self.directions not in (8, 16):
            raise ValueError(f"directions must be 8 or 16, got {self.directions}")
        if self.subpixel not in ("parabola", "equiangular", "none"):
            raise ValueError(f"subpixel must be parabola, equiangular or none, got {self.subpixel!r}")
        if not 0 <= self.p1 < self.p2:
            raise ValueError(f"need 0 <= p1 < p2, got p1={self.p1}, p2={self.p2}")
        if self.cost not in ("census", "census+grad"):
            raise ValueError(f"the sgm cost must be census or census+grad, got {self.cost!r}")


class _Stepper:
    """One step of the path recurrence for a whole front of pixels, in preallocated buffers.

    ``step(prev, cost, p2, out)``: (D, ...) int16 path costs ``out`` from the previous pixels'
    ``prev`` (a view; may be strided), the pixels' ``cost`` (broadcastable) and their ``P2`` (...).
    Level-major arrays keep every operation on contiguous planes; temporaries are allocated once.
    """

    def __init__(self, shape: tuple[int, ...], p1: int) -> None:
        self.p1 = np.int16(p1)
        self.tmp = np.empty(shape, np.int16)
        self.m = np.empty(shape[1:], np.int16)
        self.jump = np.empty(shape[1:], np.int16)

    def __call__(self, prev: np.ndarray, cost: np.ndarray, p2: np.ndarray, out: np.ndarray) -> None:
        m, tmp = self.m, self.tmp
        np.min(prev, axis=0, out=m)
        np.add(prev, self.p1, out=tmp)
        np.copyto(out, prev)
        np.minimum(out[1:], tmp[:-1], out=out[1:])
        np.minimum(out[:-1], tmp[1:], out=out[:-1])
        np.add(m, p2, out=self.jump)
        np.minimum(out, self.jump, out=out)
        np.subtract(out, m, out=out)
        np.add(out, cost, out=out, casting="unsafe")


def _p2_map(image: np.ndarray, previous: np.ndarray, p1: int, p2: int, p2_edge: float) -> np.ndarray:
    """P2 between pixels and their predecessors on a path (int16), smaller across intensity edges."""
    if p2_edge <= 0:
        return np.full(image.shape, p2, np.int16)
    v = p2 / (1.0 + np.abs(image - previous) / np.float32(p2_edge))
    return np.maximum(v, p1 + 1).astype(np.int16)


def _shifted_image(image: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """``out[y, x] = image[y - dy, x - dx]``, edge-clamped (the predecessor's intensity on a path)."""
    h, w = image.shape
    ys = np.clip(np.arange(h) - dy, 0, h - 1)
    xs = np.clip(np.arange(w) - dx, 0, w - 1)
    return image[ys][:, xs]


def _vertical_fronts(cost, total, image, p1, p2, p2_edge):
    """The six paths with a vertical component, one image row at a time for all columns and levels.

    Path order per vertical direction: coming from x - 1, from x, from x + 1. Each direction's
    path costs live in a buffer two columns wider than the image, zero at both ends (a path
    entering the image starts afresh: zero previous costs give ``L = C``); the three predecessors
    ``x - 1, x, x + 1`` are then one strided view at column offsets 0, 1, 2.
    """
    n, h, w = cost.shape
    bufs = [np.zeros((n, 2, 3, w + 2), np.int16) for _ in range(2)]
    item = bufs[0].itemsize
    row = (w + 2) * item

    def predecessors(buf):
        return np.lib.stride_tricks.as_strided(buf, shape=(n, 2, 3, w), strides=(6 * row, 3 * row, row + item, item),
                                               writeable=False)

    # P2 of each path at each pixel: (H, 2 vertical directions, 3 paths, W).
    p2s = np.stack([np.stack([_p2_map(image, _shifted_image(image, sy, dx), p1, p2, p2_edge) for dx in (1, 0, -1)],
                             axis=1) for sy in (1, -1)], axis=1)
    step = _Stepper((n, 2, 3, w), p1)
    c = np.empty((n, 2, 1, w), np.uint8)
    p2_now = np.empty((2, 3, w), np.int16)
    for i in range(h):
        yd, yu = i, h - 1 - i
        prev, new = bufs[i % 2], bufs[(i + 1) % 2]
        c[:, 0, 0], c[:, 1, 0] = cost[:, yd], cost[:, yu]
        out = new[..., 1:w + 1]
        if i == 0:
            np.copyto(out, c, casting="unsafe")
        else:
            p2_now[0], p2_now[1] = p2s[yd, 0], p2s[yu, 1]
            step(predecessors(prev), c, p2_now, out)
        t = total[:, yd]
        t += out[:, 0, 0]
        t += out[:, 0, 1]
        t += out[:, 0, 2]
        t = total[:, yu]
        t += out[:, 1, 0]
        t += out[:, 1, 1]
        t += out[:, 1, 2]


def _horizontal_fronts(cost, total, image, p1, p2, p2_edge):
    """The two horizontal paths (from the left and from the right), one column at a time for all rows,
    on a column-major copy of the volume (so that a column is a contiguous front)."""
    n, h, w = cost.shape
    cols = np.ascontiguousarray(cost.transpose(0, 2, 1))            # (D, W, H)
    acc = np.zeros((n, w, h), np.int16)
    p2s = np.stack([_p2_map(image, _shifted_image(image, 0, 1), p1, p2, p2_edge).T,
                    _p2_map(image, _shifted_image(image, 0, -1), p1, p2, p2_edge).T], axis=1)   # (W, 2, H)
    step = _Stepper((n, 2, h), p1)
    prev = np.empty((n, 2, h), np.int16)
    out = np.empty((n, 2, h), np.int16)
    c = np.empty((n, 2, h), np.uint8)
    p2_now = np.empty((2, h), np.int16)
    for j in range(w):
        xl, xr = j, w - 1 - j
        c[:, 0], c[:, 1] = cols[:, xl], cols[:, xr]
        if j == 0:
            np.copyto(out, c, casting="unsafe")
        else:
            p2_now[0], p2_now[1] = p2s[xl, 0], p2s[xr, 1]
            step(prev, c, p2_now, out)
        acc[:, xl] += out[:, 0]
        acc[:, xr] += out[:, 1]
        prev, out = out, prev
    total += acc.transpose(0, 2, 1)


def _knight_front(cost, total, image, dy, dx, p1, p2, p2_edge):
    """One of the 16-direction set's steeper paths (|dy| = 2 or |dx| = 2), row by row."""
    n, h, w = cost.shape
    ady = abs(dy)
    p2s = _p2_map(image, _shifted_image(image, dy, dx), p1, p2, p2_edge)
    step = _Stepper((n, w), p1)
    hist = [np.zeros((n, w), np.int16) for _ in range(ady + 1)]
    order = range(h) if dy > 0 else range(h - 1, -1, -1)
    xs = np.clip(np.arange(w) - dx, 0, w - 1)
    enters = (np.arange(w) - dx < 0) | (np.arange(w) - dx >= w)
    for i, y in enumerate(order):
        cur = hist[i % (ady + 1)]
        if i < ady:
            np.copyto(cur, cost[:, y], casting="unsafe")
        else:
            step(hist[(i - ady) % (ady + 1)][:, xs], cost[:, y], p2s[y], cur)
            cur[:, enters] = cost[:, y][:, enters]
        total[:, y] += cur


def aggregate(cost: np.ndarray, image: np.ndarray, *, p1: float, p2: float, p2_edge: float = 0.0,
              directions: int = 8) -> np.ndarray:
    """The sum over 8 or 16 directions of the path costs of a (D, H, W) cost volume, (D, H, W) int16.

    Costs must be integers in 0..255 and ``p2`` at most 255 (so 16 paths fit in int16).
    """
    if cost.dtype != np.uint8:
        raise ValueError("aggregate takes uint8 costs")
    if not 0 <= p1 < p2 <= 255:
        raise ValueError(f"need 0 <= p1 < p2 <= 255, got {p1}, {p2}")
    img = np.ascontiguousarray(image, dtype=np.float32)
    cost = np.ascontiguousarray(cost)
    total = np.zeros(cost.shape, np.int16)
    ip1, ip2 = round(p1), round(p2)
    _horizontal_fronts(cost, total, img, ip1, ip2, p2_edge)
    _vertical_fronts(cost, total, img, ip1, ip2, p2_edge)
    if directions == 16:
        for dy, dx in DIRECTIONS_16[8:]:
            _knight_front(cost, total, img, dy, dx, ip1, ip2, p2_edge)
    return total


def _plane_options(options: SGMOptions) -> planes.PlaneOptions:
    """The ``plane_*`` fields of ``options`` as :class:`scanner.stereo.planes.PlaneOptions` (the rest at its defaults)."""
    given = {f.name: getattr(options, f"plane_{f.name}") for f in fields(planes.PlaneOptions)
             if hasattr(options, f"plane_{f.name}")}
    return planes.PlaneOptions(**given)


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
    guide = np.asarray(left, np.float32)[..., :3] if np.ndim(left) == 3 and np.shape(left)[2] >= 3 else a
    min_disp, max_disp = check_range(min_disp, max_disp, a.shape[1])
    if not isinstance(options, SGMOptions):
        raise ScannerError("sgm options must be SGMOptions")
    timings: dict[str, float] = {}
    t = time.perf_counter()
    cost = cost_volume(a, b, cost=options.cost, min_disp=min_disp, levels=max_disp - min_disp,
                       census_window=options.census_window, grad_weight=options.grad_weight)
    timings["cost"] = time.perf_counter() - t
    t = time.perf_counter()
    total = aggregate(cost, a, p1=options.p1, p2=options.p2, p2_edge=options.p2_edge,
                      directions=options.directions)
    timings["aggregate"] = time.perf_counter() - t
    result = refine.finish(total, min_disp=min_disp, max_disp=max_disp, subpixel=options.subpixel,
                         lr_max_diff=options.lr_max_diff, uniqueness=options.uniqueness,
                         speckle_size=options.speckle_size, speckle_diff=options.speckle_diff,
                         fill=options.fill, median=options.median, timings=timings)
    todo = result.filled
    if options.planes and options.fill and result.filled.any():
        t = time.perf_counter()
        result.disparity, replaced = planes.refine_with_planes(
            result.disparity, result.filled, guide, min_disp=min_disp, max_disp=max_disp, occluded=result.occluded,
            options=_plane_options(options))
        todo = result.filled & ~replaced
        timings["planes"] = time.perf_counter() - t
    if options.wm_radius > 0 and options.fill:
        t = time.perf_counter()
        result.disparity = refine.weighted_median_fill(result.disparity, todo, guide,
                                                       radius=options.wm_radius, step=options.wm_step,
                                                       sigma_colour=options.wm_sigma, sigma_space=options.wm_space)
        timings["weighted_median"] = time.perf_counter() - t
    return result
