"""Sub-pixel projector coordinates from Gray-code stripe edges.

A Gray code alone gives each camera pixel an integer projector column, which
quantises depth into steps one projector pixel wide. The boundaries between
stripes, though, can be located to a fraction of a camera pixel: between
neighbouring pixels decoded as columns ``c`` and ``c + 1`` exactly one Gray bit
changes, and its pattern-minus-inverse signal crosses zero where the projector
coordinate is ``c + 0.5``. That crossing is independent of albedo and of the
camera's and projector's response (both signals pass through the same curve).
Between two such edges the projector coordinate is interpolated linearly
(Trobina 1995; the stripe-boundary method of many Gray-code scanners).

Columns are refined along camera rows and rows along camera columns, which
suits rigs whose baseline is roughly along the camera's x axis; pixels with no
edge on both sides within their stripe keep the stripe centre.
"""

from __future__ import annotations

import numpy as np

from scanner.decoding.graycode import GrayCodeSequence


def _trailing_zeros(values: np.ndarray) -> np.ndarray:
    v = values.astype(np.int64)
    low = v & -v
    out = np.zeros(v.shape, np.int64)
    nz = low > 0
    out[nz] = np.log2(low[nz]).round().astype(np.int64)
    return out


def _refine_along_x(coord: np.ndarray, valid: np.ndarray,
                    pairs: dict[int, tuple[np.ndarray, np.ndarray]], step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Refine stripe indices along axis 1 of (H, W) arrays; ``pairs[bit]`` = (pattern, inverse).

    ``step``: projector pixels per stripe (``coord`` is each stripe's first column).
    """
    h, w = coord.shape
    c0, c1 = coord[:, :-1], coord[:, 1:]
    is_edge = valid[:, :-1] & valid[:, 1:] & (np.abs(c1.astype(np.int32) - c0) == step)
    ys, xs = np.nonzero(is_edge)
    hi = np.maximum(c0[ys, xs], c1[ys, xs])
    bit = _trailing_zeros(hi)
    d0 = np.empty(len(ys), np.float32)
    d1 = np.empty(len(ys), np.float32)
    for b in np.unique(bit):
        sel = bit == b
        pos, neg = pairs[int(b)]
        y, x = ys[sel], xs[sel]
        d0[sel] = pos[y, x].astype(np.float32) - neg[y, x]
        d1[sel] = pos[y, x + 1].astype(np.float32) - neg[y, x + 1]
    denom = d0 - d1
    frac = np.where(np.abs(denom) > 0, d0 / np.where(denom == 0, 1, denom), 0.5)
    ok = (frac >= 0) & (frac <= 1)
    edge_pos = np.full((h, w - 1), np.nan, np.float32)
    edge_val = np.full((h, w - 1), np.nan, np.float32)
    edge_pos[ys[ok], xs[ok]] = xs[ok] + frac[ok]
    edge_val[ys[ok], xs[ok]] = hi[ok] - 0.5
    has = ~np.isnan(edge_pos)

    idx = np.arange(w - 1)
    # Nearest edge strictly left of pixel x is stored at index <= x - 1; nearest right at index >= x.
    left = np.where(has, idx, -1).astype(np.int32)
    np.maximum.accumulate(left, axis=1, out=left)
    left = np.concatenate([np.full((h, 1), -1), left], axis=1)            # for pixel x: edges < x
    right = np.where(has, idx, w).astype(np.int32)
    right = np.minimum.accumulate(right[:, ::-1], axis=1)[:, ::-1]
    right = np.concatenate([right, np.full((h, 1), w)], axis=1)           # for pixel x: edges >= x
    rows = np.arange(h)[:, None]
    lv = left >= 0
    rv = right < w - 1
    li = np.clip(left, 0, w - 2)
    ri = np.clip(right, 0, w - 2)
    el, vl = edge_pos[rows, li], edge_val[rows, li]
    er, vr = edge_pos[rows, ri], edge_val[rows, ri]
    c = coord.astype(np.float32)
    # The stripe [c, c + step) has its edges at c - 0.5 and c + step - 0.5 (either on the left).
    lo, up = c - 0.5, c + (step - 0.5)
    both = valid & lv & rv & (((vl == lo) & (vr == up)) | ((vl == up) & (vr == lo))) & (er > el)
    x = np.arange(w, dtype=np.float32)[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        interp = vl + (x - el) / (er - el) * (vr - vl)
    out = np.where(both, interp, c + 0.5 * (step - 1)).astype(np.float32)
    out[~valid] = np.nan
    return out, both


def refine_stripes(coord: np.ndarray, valid: np.ndarray, frames, sequence: GrayCodeSequence, *,
                   axis: str, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel projector coordinates for one axis of a Gray-code decoding.

    Parameters
    ----------
    coord, valid : (H, W) arrays
        Integer projector column (``axis="col"``) or row (``axis="row"``) and
        its validity, from :func:`scanner.decoding.graycode.decode_gray_code`.
    frames : sequence of (H, W) arrays
        The captured frames, in the order of ``sequence``.
    sequence : GrayCodeSequence
    axis : {"col", "row"}
    step : int
        Projector pixels per decoded stripe (the decoding's ``column_step`` or ``row_step``:
        above 1 when its finest bits were left out).

    Returns
    -------
    coordinate : (H, W) float32
        Continuous projector coordinate (pixel-centre convention), NaN where invalid.
    refined : (H, W) bool
        Pixels that lay between two located edges (the others keep the stripe centre).
    """
    if axis not in ("col", "row"):
        raise ValueError(f"axis must be 'col' or 'row', got {axis!r}")
    by_name = {s.name: i for i, s in enumerate(sequence.specs)}
    bits = sorted({s.bit for s in sequence.specs if s.axis == axis})
    pairs = {b: (np.asarray(frames[by_name[f"{axis}_bit{b}"]]), np.asarray(frames[by_name[f"{axis}_bit{b}_inv"]]))
             for b in bits}
    if axis == "col":
        return _refine_along_x(coord, valid, pairs, step)
    out, refined = _refine_along_x(coord.T, valid.T, {b: (p.T, n.T) for b, (p, n) in pairs.items()}, step)
    return np.ascontiguousarray(out.T), np.ascontiguousarray(refined.T)
