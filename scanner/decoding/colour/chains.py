"""Two-dimensional consistency for the row-wise colour-stripe decoder (:mod:`scanner.decoding.colour.decode`).

Rows are decoded independently; a stripe boundary, however, is one
projected transition all along its curve down the image. So:

- :func:`edge_chains` follows each boundary from row to row and
  :func:`chain_vote` gives a chain's edges the transition most of them were
  matched with (rows whose colours were too weak to decide get it too);
- :func:`vertical_check` drops decoded pixels no neighbouring row agrees with;
- :func:`vertical_fill` closes short vertical gaps whose ends agree.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph


def edge_chains(rows: np.ndarray, xs: np.ndarray, change: np.ndarray, reliable: np.ndarray, *,
                 max_dx_px: float = 1.5, strong: float = 0.25) -> np.ndarray:
    """Chain id of each edge (flat, sorted by row then x): a stripe boundary followed down the image.

    Each edge is linked to the nearest edge of the next row when it is at most ``max_dx_px``
    away, no other edge of its row is nearer to that one, and their colour changes agree (no
    channel reliable on both that changes strongly on one and the other way, or not at all, on
    the other). The colour test keeps an albedo edge that crosses a stripe boundary from joining
    its chain; the links' connected components are the chains.
    """
    n = len(rows)
    if n == 0:
        return np.zeros(0, np.int64)
    span = float(xs.max()) + 4.0
    key = rows.astype(np.float64) * span + xs
    below = np.searchsorted(key, (rows + 1) * span + xs)
    cand = np.stack([below - 1, below])
    cand = np.clip(cand, 0, n - 1)
    dx = np.where(rows[cand] == rows + 1, np.abs(xs[cand] - xs), np.inf)
    pick = dx.argmin(axis=0)
    j = cand[pick, np.arange(n)]
    d = dx[pick, np.arange(n)]
    i = np.nonzero(d <= max_dx_px)[0]
    j, d = j[i], d[i]
    o = np.lexsort((d, j))                       # one link into each edge: the nearest
    first = np.r_[True, j[o][1:] != j[o][:-1]]
    i, j = i[o][first], j[o][first]
    both = reliable[i] & reliable[j]
    ci, cj = change[i], change[j]
    si, sj = np.abs(ci) > strong, np.abs(cj) > strong
    conflict = both & (((si & sj) & (np.sign(ci) != np.sign(cj))) | (si & (np.abs(cj) < 0.4 * strong))
                       | (sj & (np.abs(ci) < 0.4 * strong)))
    keep = ~conflict.any(axis=1)
    graph = scipy.sparse.coo_matrix((np.ones(int(keep.sum())), (i[keep], j[keep])), shape=(n, n))
    _, labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
    return labels.astype(np.int64)


def chain_vote(match: np.ndarray, chain: np.ndarray, rows: np.ndarray, score: np.ndarray, *,
                min_support: int, min_purity: float, min_score: float) -> np.ndarray:
    """Per-edge transitions after a vote along each chain (flat edge order; -1: none).

    A stripe boundary is one transition all along its camera curve, so the transition most of a
    chain's matched edges took is given to all its edges (where their own colour change does not
    contradict it: score >= ``min_score``); chains with too few matched edges or too mixed a vote
    keep their edges' own matches. A transition kept twice on one row goes to the better-supported chain.
    """
    t = score.shape[1]
    matched = match >= 0
    if not matched.any():
        return match
    n_chain = int(chain.max()) + 1
    key = chain[matched].astype(np.int64) * t + match[matched]
    uk, cnt = np.unique(key, return_counts=True)
    uc = uk // t
    total = np.bincount(uc, weights=cnt, minlength=n_chain)
    order = np.lexsort((-cnt, uc))
    first = np.r_[True, uc[order][1:] != uc[order][:-1]]
    best_c, best_t, best_n = uc[order][first], (uk % t)[order][first], cnt[order][first]
    chain_t = np.full(n_chain, -1, np.int64)
    chain_n = np.zeros(n_chain, np.int64)
    good = (best_n >= min_support) & (best_n >= min_purity * total[best_c])
    chain_t[best_c[good]] = best_t[good]
    chain_n[best_c[good]] = best_n[good]
    voted = chain_t[chain]
    ok = voted >= 0
    ok[ok] = score[np.nonzero(ok)[0], voted[ok]] >= min_score
    out = np.where(ok, voted, np.where(chain_t[chain] >= 0, -1, match))
    # One edge per transition and row: the best-supported chain keeps it.
    has = np.nonzero(out >= 0)[0]
    support = np.where(ok, chain_n[chain], 0)[has]
    rk = rows[has].astype(np.int64) * t + out[has]
    o = np.lexsort((-support, rk))
    dup = np.r_[False, rk[o][1:] == rk[o][:-1]]
    out[has[o][dup]] = -1
    return out


def vertical_check(px: np.ndarray, conf: np.ndarray, tolerance_px: float) -> None:
    """Drop decodings that agree with neither the row above nor the row below.

    Rows are decoded independently, and a wrong match makes a horizontal streak one row high;
    the stripes run roughly along the camera's columns, so a correct decoding is continued by a
    neighbouring row (except at the rare pixel where a depth edge runs along a row).
    """
    up = np.full_like(px, np.nan)
    down = np.full_like(px, np.nan)
    up[1:] = px[:-1]
    down[:-1] = px[1:]
    with np.errstate(invalid="ignore"):
        agree = (np.abs(px - up) <= tolerance_px) | (np.abs(px - down) <= tolerance_px)
    drop = np.isfinite(px) & ~agree
    px[drop] = np.nan
    conf[drop] = 0.0


def vertical_fill(px: np.ndarray, conf: np.ndarray, lit: np.ndarray, max_rows: int, tolerance_px: float) -> None:
    """Fill short vertical gaps between decoded pixels of one column that agree (2D consistency).

    Rows are decoded one at a time, so a row where the colours were too weak leaves a gap a
    few rows high across stripes that the rows above and below decoded. Stripes run along the
    camera columns, so the projector column changes little from row to row: a gap of at most
    ``max_rows`` lit pixels whose ends agree within ``tolerance_px`` is interpolated linearly.
    """
    h = px.shape[0]
    ok = np.isfinite(px)
    idx = np.where(ok, np.arange(h)[:, None], -1)
    above = np.maximum.accumulate(idx, axis=0)
    idx_b = np.where(ok, np.arange(h)[:, None], h)
    below = np.minimum.accumulate(idx_b[::-1], axis=0)[::-1]
    cand = ~ok & lit & (above >= 0) & (below < h) & (below - above - 1 <= max_rows)
    ys, xs = np.nonzero(cand)
    a, b = above[ys, xs], below[ys, xs]
    pa, pb = px[a, xs], px[b, xs]
    good = np.abs(pa - pb) <= tolerance_px
    ys, xs, a, b, pa, pb = ys[good], xs[good], a[good], b[good], pa[good], pb[good]
    f = (ys - a) / (b - a)
    px[ys, xs] = pa + f * (pb - pa)
    conf[ys, xs] = np.minimum(conf[a, xs], conf[b, xs])



def smooth_edges(rows: np.ndarray, transition: np.ndarray, x: np.ndarray, shape: tuple[int, int], *,
                 half_rows: int, tolerance_px: float) -> np.ndarray:
    """Sub-pixel edge positions averaged along their stripe boundary over ``2 * half_rows + 1`` rows.

    Matched edges (``rows``, ``transition``, ``x``: flat) of one transition on nearby rows lie on one
    boundary curve, and each row's position has its own noise. Pairs of rows symmetric about an
    edge (``r - d`` and ``r + d``, both matched and within ``tolerance_px`` camera pixels of the
    straight line through them) are averaged in, which keeps the curve's slope and divides the
    noise; at depth edges or wrong matches the pair is left out.
    """
    h, n_tr = shape
    grid = np.full((h, n_tr), np.nan)
    grid[rows, transition] = x
    total = grid.copy()
    count = np.ones_like(grid)
    for d in range(1, half_rows + 1):
        up = np.full_like(grid, np.nan)
        down = np.full_like(grid, np.nan)
        up[d:] = grid[:-d]
        down[:-d] = grid[d:]
        mid = 0.5 * (up + down)
        with np.errstate(invalid="ignore"):
            near = np.abs(mid - grid) <= tolerance_px
        total += np.where(near, 2 * mid, 0.0)
        count += 2 * near
    return (total / count)[rows, transition]
