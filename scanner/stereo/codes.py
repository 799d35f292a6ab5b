"""Matching decoded projector codes along rectified rows (structured-light-assisted stereo).

Both cameras decode the projected codes (Gray code, phase): each pixel gets the continuous
projector column ``u`` and row ``v`` it sees. In the rectified pair a left pixel's match is the
point on the same row of the right image whose code equals its own: between two neighbouring
right pixels ``xr`` and ``xr + 1`` whose column codes bracket the left's ``u`` (and differ by
less than ``max_code_step``: no depth edge between them), at ``xr + t`` with ``t`` from linear
interpolation; the row code must agree within ``max_row_code_diff``. This is how the Middlebury
2003 ground truth was made (Scharstein & Szeliski 2003): the projector is only a source of
unique labels and needs no calibration. Matching runs in both directions and is cross-checked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanner.stereo import refine
from scanner.stereo.disparity import DisparityMap, check_range

_SLOTS = 4


@dataclass(frozen=True)
class CodeMatchOptions:
    """Options of :func:`match_codes`.

    Attributes
    ----------
    max_code_step : float
        Largest column-code change between neighbouring right pixels still interpolated (projector px).
    max_row_code_diff : float
        Largest row-code difference of a match (projector px); ignored where a view has no row codes.
    lr_max_diff : float
        Cross-check tolerance (pixels); negative: no check.
    """

    max_code_step: float = 3.0
    max_row_code_diff: float = 1.5
    lr_max_diff: float = 2.0


def _segments(u: np.ndarray, max_step: float):
    """Neighbouring pixel pairs ``(y, x), (y, x + 1)`` whose codes may be interpolated between."""
    u0, u1 = u[:, :-1], u[:, 1:]
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(u0) & np.isfinite(u1) & (np.abs(u1 - u0) < max_step)
    ys, xs = np.nonzero(ok)
    return ys, xs, u0[ys, xs], u1[ys, xs]


def _one_way(u_ref, v_ref, u_other, v_other, min_disp, max_disp, sign, options):
    """Sub-pixel matches of the reference view's codes in the other view (``x_other = x - sign * d``).

    The other view's segments are indexed by row and integer code (``_SLOTS`` per key: a code
    spans two neighbouring segments, and may be seen again on another surface of the row), so each reference pixel looks up its candidates directly:
    O(pixels), whatever the disparity range.
    """
    h, w = u_ref.shape
    ys, xs, a, b = _segments(u_other, options.max_code_step)
    lo = np.floor(np.minimum(a, b)).astype(np.int64)
    hi = np.floor(np.maximum(a, b)).astype(np.int64)
    base = int(min(lo.min(initial=0), np.nanmin(u_ref, initial=0.0)) - 1)
    span = int(max(hi.max(initial=0), np.nanmax(u_ref, initial=0.0)) + 2 - base)
    seg = np.arange(len(ys))
    n_keys = hi - lo + 1
    rep = np.repeat(seg, n_keys)
    offset = np.arange(len(rep)) - np.repeat(np.cumsum(n_keys) - n_keys, n_keys)
    keys_all = ys[rep] * span + (lo[rep] + offset - base)
    order = np.argsort(keys_all, kind="stable")
    keys_sorted, ids_sorted = keys_all[order], rep[order]
    first = np.r_[True, keys_sorted[1:] != keys_sorted[:-1]] if len(keys_sorted) else np.zeros(0, bool)
    rank = np.arange(len(keys_sorted)) - np.maximum.accumulate(np.where(first, np.arange(len(keys_sorted)), 0))
    slots = []
    for k in range(_SLOTS):
        table = np.full(h * span, -1, np.int64)
        sel = rank == k
        table[keys_sorted[sel]] = ids_sorted[sel]
        slots.append(table)
    ry, rx = np.nonzero(np.isfinite(u_ref))
    code = u_ref[ry, rx]
    keys = ry * span + (np.floor(code).astype(np.int64) - base)
    best_d = np.full((h, w), np.nan, np.float32)
    best_cost = np.full((h, w), np.inf, np.float32)
    use_rows = v_ref is not None and v_other is not None
    for table in slots:
        cand = table[keys]
        have = cand >= 0
        c = np.where(have, cand, 0)
        u0, u1 = a[c], b[c]
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (code - u0) / (u1 - u0)
        good = have & (t >= 0) & (t <= 1)
        x_match = xs[c] + np.where(good, t, 0.0)
        disp = sign * (rx - x_match)
        good &= (disp >= min_disp) & (disp < max_disp)
        cost = np.zeros(len(ry), np.float32)
        if use_rows:
            with np.errstate(invalid="ignore"):
                vo = v_other[ys[c], xs[c]] * (1 - t) + v_other[ys[c], xs[c] + 1] * t
                dv = np.abs(vo - v_ref[ry, rx])
                good &= ~(dv > options.max_row_code_diff)          # NaN (no row code) does not reject
            cost = np.where(np.isfinite(dv), dv, 0.0).astype(np.float32)
        better = good & (cost < best_cost[ry, rx])
        best_d[ry[better], rx[better]] = disp[better]
        best_cost[ry[better], rx[better]] = cost[better]
    return best_d, best_cost


def match_codes(u_left: np.ndarray, u_right: np.ndarray, *, v_left: np.ndarray | None = None,
                v_right: np.ndarray | None = None, min_disp: int = 0, max_disp: int = 64,
                options: CodeMatchOptions = CodeMatchOptions()) -> DisparityMap:
    """Disparities of the left view from rectified code maps (NaN where a pixel has no code).

    Returns a :class:`DisparityMap` whose confidence is 1 for matches that pass the checks
    (``1 - row-code difference / max_row_code_diff`` when row codes are given).
    """
    min_disp, max_disp = check_range(min_disp, max_disp, u_left.shape[1])
    u_left, u_right = (np.asarray(a, dtype=np.float32) for a in (u_left, u_right))
    if u_left.shape != u_right.shape:
        raise ValueError("the code maps must have one shape")
    disp, cost = _one_way(u_left, v_left, u_right, v_right, min_disp, max_disp, 1, options)
    if options.lr_max_diff >= 0:
        # Right reference: the left pixel of a right pixel xr's match is at xr + d.
        disp_r, _ = _one_way(u_right, v_right, u_left, v_left, min_disp, max_disp, -1, options)
        # lr_check looks the right map up at round(x - d): the right map holds right-reference disparities.
        disp, _ = refine.lr_check(disp, disp_r, float(options.lr_max_diff))
    if v_left is not None and v_right is not None:
        conf = np.clip(1.0 - cost / max(options.max_row_code_diff, 1e-6), 0.05, 1.0)
    else:
        conf = np.ones(disp.shape, np.float32)
    conf = np.where(np.isfinite(disp), conf, 0.0).astype(np.float32)
    return DisparityMap(disp, conf, min_disp, max_disp)
