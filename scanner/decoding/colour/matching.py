"""Row-wise matching of detected colour edges to projected transitions (:mod:`scanner.decoding.colour.decode`).

All functions work on every row at once: edges are packed per row into
``(R, M)`` slots (left to right), and a match is the transition index an
edge is assigned (-1 for none).

- :func:`dp_match_rows`: one pass of the order-preserving dynamic programme;
- :func:`run_links`, :func:`keep_runs`, :func:`filter_runs`: runs of edges
  matched to consecutive transitions, the unit a De Bruijn window makes unique;
- :func:`spacing_check`: matched edges at the wrong place (a stripe's width
  jumps across them);
- :func:`grow_runs`: runs extended edge by edge where the window is too short.

Hand-written (no library does this matching); see the decoder's docstring.
"""

from __future__ import annotations

import numpy as np


def dp_match_rows(score: np.ndarray, code: np.ndarray, free_edge: np.ndarray, free_tr: np.ndarray,
                  min_score: float, skip_cost: float) -> np.ndarray:
    """One order-preserving DP matching per row; returns (R, M) matched transition or -1.

    ``score`` (R, M, C) scores each edge against each distinct transition code, ``code`` (T,)
    is the code of each projected transition (a few dozen codes, against hundreds of
    transitions, so the (R, M, T) table is never formed).

    ``V[i, j]`` is the best total over the first ``i`` transitions and ``j`` edges: skipping an
    edge is free, skipping a transition between two matches costs ``skip_cost`` (a continuous
    surface shows consecutive stripes; without it a run could jump anywhere the pattern repeats
    its visible channels), and transitions before the first match and after the last are free.
    """
    r, m, _ = score.shape
    t = len(code)
    # Per code, contiguous (C, R, M): edges not free or scoring too low never match.
    by_code = np.where(free_edge[None] & (np.moveaxis(score, 2, 0) >= min_score), np.moveaxis(score, 2, 0),
                       -np.inf).astype(np.float32)
    tr_free = np.ascontiguousarray(free_tr.T)           # (T, R)

    def s_of(rows, edges, trs):
        return np.where(free_tr[rows, trs], by_code[code[trs], rows, edges], -np.inf)

    v_prev = np.zeros((r, m + 1), np.float32)
    tables = np.empty((t + 1, r, m + 1), np.float32)
    tables[0] = v_prev
    cost = np.float32(skip_cost)
    for i in range(t):
        s_i = np.where(tr_free[i][:, None], by_code[code[i]], -np.inf)
        a = v_prev - cost
        a[:, 0] = 0.0                                   # free start at any transition
        np.maximum(a[:, 1:], v_prev[:, :-1] + s_i, out=a[:, 1:])
        v_prev = np.maximum.accumulate(a, axis=1)
        tables[i + 1] = v_prev
    # Backtrack all rows together from the best end (free trailing transitions).
    match = np.full((r, m), -1, np.int64)
    i = tables[:, :, m].argmax(axis=0)
    j = np.full(r, m)
    rows = np.arange(r)
    for _ in range(t + m):
        active = (i > 0) & (j > 0)
        if not active.any():
            break
        ia, ja, ra = i[active], j[active], rows[active]
        here = tables[ia, ra, ja]
        left = tables[ia, ra, ja - 1]
        took = tables[ia - 1, ra, ja - 1] + s_of(ra, ja - 1, ia - 1)
        go_left = here == left
        is_match = ~go_left & (here == took) & np.isfinite(took)
        match[ra[is_match], ja[is_match] - 1] = ia[is_match] - 1
        new_i = np.where(go_left, ia, ia - 1)
        new_j = np.where(go_left | is_match, ja - 1, ja)
        i[active], j[active] = new_i, new_j
        # A path reaching V = 0 by skipping up can stop: the rest is unmatched.
        done = tables[new_i, ra, new_j] <= 0
        i[ra[done]] = 0
    return match


def run_links(match: np.ndarray, xpos: np.ndarray, max_gap: int, min_stripe_px: float) -> np.ndarray:
    """(R, M) bool: matched edge j continues the run of matched edge j-1.

    Their transitions must be consecutive, or up to ``max_gap`` apart (transitions the camera did not
    see, e.g. a channel the surface does not reflect) when the camera spacing per stripe agrees
    with the previous link's within a factor of 1.5. Stripes narrower than ``min_stripe_px`` camera
    pixels (surfaces seen at a grazing angle) are not linked: their colours blur together.
    """
    r, m = match.shape
    link = np.zeros((r, m), bool)
    if m < 2:
        return link
    gap = match[:, 1:] - match[:, :-1]
    both = (match[:, 1:] >= 0) & (match[:, :-1] >= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        per_stripe = (xpos[:, 1:] - xpos[:, :-1]) / gap
    with np.errstate(invalid="ignore"):
        ok = both & (gap >= 1) & (gap <= max_gap) & (per_stripe >= min_stripe_px)
    prev = np.full((r, m - 1), np.nan)
    prev[:, 1:] = np.where(ok[:, :-1] & (gap[:, :-1] == 1), per_stripe[:, :-1], np.nan)
    nxt = np.full((r, m - 1), np.nan)
    nxt[:, :-1] = np.where(ok[:, 1:] & (gap[:, 1:] == 1), per_stripe[:, 1:], np.nan)
    ref = np.where(np.isfinite(prev), prev, nxt)
    with np.errstate(invalid="ignore"):
        spacing_ok = np.isfinite(ref) & (per_stripe < 1.5 * ref) & (per_stripe > ref / 1.5)
    link[:, 1:] = ok & ((gap == 1) | spacing_ok)
    return link


def keep_runs(match: np.ndarray, link: np.ndarray, min_run: int) -> np.ndarray:
    """Keep matches in runs of >= min_run linked edges."""
    r, m = match.shape
    # Run lengths by a forward and a backward scan of link.
    fwd = np.zeros((r, m), np.int64)
    bwd = np.zeros((r, m), np.int64)
    for j in range(1, m):
        fwd[:, j] = np.where(link[:, j], fwd[:, j - 1] + 1, 0)
    for j in range(m - 2, -1, -1):
        bwd[:, j] = np.where(link[:, j + 1], bwd[:, j + 1] + 1, 0)
    keep = (match >= 0) & (fwd + bwd + 1 >= min_run)
    return np.where(keep, match, -1)


def filter_runs(match: np.ndarray, xpos: np.ndarray, *, max_gap: int, min_stripe_px: float,
                min_run: int) -> np.ndarray:
    """``match`` with the matches outside runs of ``min_run`` linked edges removed.

    Runs are found among each row's matched edges (unmatched edges between two matched ones do
    not break a run).
    """
    order = np.argsort(match < 0, axis=1, kind="stable")
    compact = np.take_along_axis(match, order, axis=1)
    link = run_links(compact, np.take_along_axis(xpos, order, axis=1), max_gap, min_stripe_px)
    kept = keep_runs(compact, link, min_run)
    out = np.empty_like(match)
    np.put_along_axis(out, order, kept, axis=1)
    return out


def spacing_check(match: np.ndarray, xpos: np.ndarray, ratio: float) -> np.ndarray:
    """Drop matched edges (rows compacted: matched edges first, in order) whose stripes on either side differ in width by more than ``ratio``.

    The stripe width in the camera changes slowly across a smooth surface; an edge matched with a
    transition but detected at the wrong place (an albedo edge inside a stripe whose own edge was
    missed) makes one neighbouring stripe narrow and the other wide.
    """
    if match.shape[1] < 3:
        return match
    gap = (match[:, 1:] - match[:, :-1]).astype(np.float64)
    both = (match[:, 1:] >= 0) & (match[:, :-1] >= 0) & (gap >= 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        per = np.where(both, (xpos[:, 1:] - xpos[:, :-1]) / gap, np.nan)
        dev = np.abs(np.log(per[:, :-1] / per[:, 1:]))
    dev = np.nan_to_num(dev, nan=0.0)
    # The misplaced edge is where the widths jump most (its neighbours see half the jump).
    left = np.pad(dev, ((0, 0), (1, 0)))[:, :-1]
    right = np.pad(dev, ((0, 0), (0, 1)))[:, 1:]
    bad = (dev > np.log(ratio)) & (dev >= left) & (dev >= right)
    out = match.copy()
    out[:, 1:-1][bad] = -1
    return out


def grow_runs(t_edge: np.ndarray, rows: np.ndarray, xs: np.ndarray, score: np.ndarray, *, steps: int,
               min_score: float) -> np.ndarray:
    """Extend runs of matched edges (flat, sorted by row then x) by the unmatched edges next to them.

    An edge next to a run's end, one camera stripe width (of the run's last stripe, within a factor
    of 1.5) beyond it, continues the run with the next transition when its colour change does not
    contradict it: runs shorter than the De Bruijn window at silhouettes and shadows are recovered.
    """
    t_edge = t_edge.copy()
    n_tr = score.shape[1]
    n = len(t_edge)
    for _ in range(steps):
        grown = False
        for d in (1, -1):                       # grow rightwards, then leftwards
            j = np.arange(2, n) if d == 1 else np.arange(0, n - 2)
            a, b = j - d, j - 2 * d             # the run's last and second-last edge
            same = (rows[a] == rows[j]) & (rows[b] == rows[j])
            ta, tb = t_edge[a], t_edge[b]
            nt = ta + d
            cand = same & (t_edge[j] < 0) & (ta >= 0) & (tb == ta - d) & (nt >= 0) & (nt < n_tr)
            j, a, b, nt = j[cand], a[cand], b[cand], nt[cand]
            step, prev = np.abs(xs[j] - xs[a]), np.abs(xs[a] - xs[b])
            fits = (step < 1.5 * prev) & (step > prev / 1.5) & (score[j, nt] >= min_score)
            j, nt = j[fits], nt[fits]
            # The transition must not be used elsewhere on the row already.
            used = set((rows[t_edge >= 0].astype(np.int64) * n_tr + t_edge[t_edge >= 0]).tolist())
            key = rows[j].astype(np.int64) * n_tr + nt
            free = ~np.isin(key, np.fromiter(used, np.int64, len(used)))
            _, first = np.unique(key[free], return_index=True)
            sel = np.nonzero(free)[0][first]
            if len(sel):
                t_edge[j[sel]] = nt[sel]
                grown = True
        if not grown:
            break
    return t_edge

