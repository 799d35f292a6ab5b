"""Today's (before issue 16) sub-pixel stripe edges, in numpy."""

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
                    pairs: dict[int, tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Refine integer stripe indices along axis 1 of (H, W) arrays; ``pairs[bit]`` = (pattern, inverse)."""
    h, w = coord.shape
    c0, c1 = coord[:, :-1], coord[:, 1:]
    is_edge = valid[:, :-1] & valid[:, 1:] & (np.abs(c1 - c0) == 1)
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
    both = valid & lv & rv & (np.abs(vl - c) == 0.5) & (np.abs(vr - c) == 0.5) & (vl != vr) & (er > el)
    x = np.arange(w, dtype=np.float32)[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        interp = vl + (x - el) / (er - el) * (vr - vl)
    out = np.where(both, interp, c).astype(np.float32)
    out[~valid] = np.nan
    return out, both


def refine_stripes(coord: np.ndarray, valid: np.ndarray, frames, sequence: GrayCodeSequence, *,
                   axis: str) -> tuple[np.ndarray, np.ndarray]:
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
        return _refine_along_x(coord, valid, pairs)
    out, refined = _refine_along_x(coord.T, valid.T, {b: (p.T, n.T) for b, (p, n) in pairs.items()})
    return np.ascontiguousarray(out.T), np.ascontiguousarray(refined.T)
