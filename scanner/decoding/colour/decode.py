"""One-shot colour structured light: De Bruijn colour stripes decoded by multi-pass dynamic programming.

After Zhang, Curless & Seitz, "Rapid shape acquisition using color
structured light and multi-pass dynamic programming" (3DPVT 2002). The
pattern (:mod:`scanner.decoding.colour.pattern`) is vertical stripes of the binary RGB
colours; each stripe's colour is its left neighbour's XORed with a
*transition* ``t in {1..7}`` (which channels change), any 3 consecutive
transitions occurring once.

Decoding one camera frame, a scanline at a time (vectorised over all rows):

1. **Edges**: local maxima along x of the colour gradient normalised by the
   local brightness, located to sub-pixel precision by a parabola, on frames
   linearised first (``camera_gamma``).
2. **Colour change** of each edge: the mean colour of the camera pixels of
   the segment left and right of it (up to the neighbouring edges) gives, per
   channel, ``e = (R - L) / level``, ``level`` being that channel's brightest
   value on the surface nearby. The surface's own colour cancels in the
   ratio, so the object may be multi-coloured; channels the surface does not
   reflect carry no information and are left out of the score.
3. **Score** of matching a detected edge with projected transition ``q``
   (per channel -1, 0 or +1): per reliable channel ``q * e / tau`` (or
   ``1 - |e| / tau`` where the channel does not change), clipped to [-1, 1];
   the edge's score is the smallest over its reliable channels.
4. **Dynamic programming** along the scanline finds the order-preserving
   matching of detected edges to projected transitions with the highest total
   score, skipping edges freely (albedo edges, noise) and transitions at a
   cost (``skip_cost``: a smooth surface shows consecutive stripes), in
   several **passes** (the paper's remedy for occlusions, which break the
   order): what one pass matched is removed before the next
   (:mod:`scanner.decoding.colour.matching`).
5. Matches are kept only in runs of at least ``min_run`` (3, the De Bruijn
   window) edges matched to consecutive transitions, which makes each one
   unique in the pattern.
6. **Along the stripes** (:mod:`scanner.decoding.colour.chains`; not in the paper,
   whose rows are independent): edges are chained from row to row, and a
   chain's edges all take the transition most of its matched edges took, so
   rows whose colours were too weak (saturated surface colours, where two
   channels of three hardly reflect) are decoded from their neighbours; runs
   then grow edge by edge at their ends, and matched edges where the stripe
   width jumps (albedo edges matched instead of a missed stripe edge) are dropped.
7. **Dense columns**: between two linked matched edges projector columns are
   interpolated linearly in camera x (a stripe is a few camera pixels wide),
   and extended by at most one stripe beyond a run's ends; a decoding no
   neighbouring row agrees with is dropped, and short vertical gaps whose
   ends agree are filled.

No library implements this decoder (OpenCV's structured-light module has
Gray code and phase shifting only), hence these modules.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from scanner.decoding.colour.chains import (
    chain_vote,
    edge_chains,
    smooth_edges,
    vertical_check,
    vertical_fill,
)
from scanner.decoding.colour.edges import (
    channel_max,
    colour_changes,
    detect_edges,
    to_linear,
    transition_scores,
)
from scanner.decoding.colour.matching import (
    dp_match_rows,
    filter_runs,
    grow_runs,
    run_links,
    spacing_check,
)
from scanner.decoding.colour.pattern import (
    ColourStripeSequence,
    colour_stripe_sequence,
    de_bruijn,
    mixed_transitions,
)

__all__ = ["ColourDecodeOptions", "ColourStripeDecoding", "ColourStripeSequence", "colour_stripe_sequence",
           "de_bruijn", "decode_colour_stripes", "mixed_transitions"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ColourDecodeOptions:
    """Options of :func:`decode_colour_stripes`.

    Attributes
    ----------
    edge_threshold : float
        Minimum normalised colour gradient (per pixel, relative to brightness) of an edge.
    blur_px : float
        Smoothing across the stripes before edge detection.
    tau : float
        Relative colour change that counts as a full channel flip.
    channel_floor : float
        A channel is left out of an edge's score when its brighter side is below this fraction
        of the edge's brightest channel (the surface barely reflects that colour) ...
    dark_level : float
        ... or below this absolute level (0..1 of full scale).
    min_score : float
        Matches scoring less are not taken.
    min_run : int
        Shortest run of edges matched to consecutive transitions that is kept.
    passes : int
        Dynamic-programming passes.
    skip_cost : float
        DP cost of each projected transition skipped between two matched edges.
    min_stripe_px : float
        Narrowest stripe (camera pixels) decoded.
    vertical_tolerance_px : float
        A decoding must agree within this (projector pixels) with the row above or below; 0 disables.
    max_gap : int
        Two matched edges may be this many transitions apart and still be one run (the camera
        missed the transitions between them) when their spacing agrees with the stripe width.
    margin_px : float
        Pixels next to an edge left out of the colour averages (blur).
    level_window_px : float
        Half-width of the window in which a channel's level on the surface is taken (its maximum).
    camera_gamma : float
        The camera's encoding gamma (value = linear ** camera_gamma, the convention of
        :mod:`calibration.projector_response` and the phase decoder; about 1/2.2). Frames are
        linearised first, because a blurred edge located on gamma-encoded values shifts towards
        its dark side by a good fraction of a pixel. 1.0 for linear (raw) frames.
    extend_stripes : float
        A run's projector columns are extrapolated this many (camera) stripe widths beyond its
        first and last edge, up to the next detected edge, over pixels brighter than ``dark_level``.
    chain_support : int
        A chain's vote counts when at least this many of its edges took the winning transition
        (:func:`scanner.decoding.colour.chains.chain_vote`); 0 disables the chain vote.
    chain_purity : float
        ... and they are at least this fraction of its matched edges.
    chain_min_score : float
        An edge takes its chain's (or a growing run's) transition unless it scores below this.
    grow_steps : int
        Edges by which a run may grow at each end (:func:`scanner.decoding.colour.matching.grow_runs`).
    chain_rounds : int
        Rounds of chain vote and run growing.
    spacing_ratio : float
        Matched edges where the camera stripe width jumps by more than this factor are dropped
        (:func:`scanner.decoding.colour.matching.spacing_check`); 0 disables.
    fill_rows, fill_tolerance_px : int, float
        Vertical gaps of at most ``fill_rows`` pixels whose ends agree within ``fill_tolerance_px``
        (projector pixels) are interpolated (:func:`scanner.decoding.colour.chains.vertical_fill`); 0 disables.
    edge_smooth_rows, edge_smooth_tolerance_px : int, float
        Matched edges' sub-pixel positions are averaged along their boundary over this many rows
        each side, with neighbours within the tolerance (camera pixels;
        :func:`scanner.decoding.colour.chains.smooth_edges`); 0 disables. Averaging the dense columns
        instead did not help (interpolation spreads each row's edge error over its stripes).
    """

    edge_threshold: float = 0.08
    blur_px: float = 0.8
    tau: float = 0.4
    channel_floor: float = 0.05
    dark_level: float = 0.01
    min_score: float = 0.2
    min_run: int = 3
    passes: int = 2
    max_gap: int = 2
    skip_cost: float = 0.4
    min_stripe_px: float = 3.0
    vertical_tolerance_px: float = 1.0
    margin_px: float = 1.0
    level_window_px: float = 12.0
    camera_gamma: float = 1 / 2.2
    extend_stripes: float = 1.0
    chain_support: int = 2
    chain_purity: float = 0.6
    chain_min_score: float = -0.6
    grow_steps: int = 3
    chain_rounds: int = 1
    spacing_ratio: float = 1.8
    fill_rows: int = 40
    fill_tolerance_px: float = 1.5
    edge_smooth_rows: int = 1
    edge_smooth_tolerance_px: float = 0.5


@dataclass(eq=False)
class ColourStripeDecoding:
    """Result of :func:`decode_colour_stripes`.

    Attributes
    ----------
    projector_x : (H, W) float32
        Projector column seen by each pixel, NaN where not decoded.
    confidence : (H, W) float32
        Score of the matches the column was interpolated from (0 where not decoded).
    edges_found, edges_matched : int
    edge_rows, edge_x : (E,) int64, float64
        Row and sub-pixel column of every detected edge (sorted by row, then x).
    edge_transition : (E,) int64
        The projected transition each edge was matched with in the end (-1: none).
    """

    projector_x: np.ndarray
    confidence: np.ndarray
    edges_found: int
    edges_matched: int
    edge_rows: np.ndarray
    edge_x: np.ndarray
    edge_transition: np.ndarray


def _fill(px: np.ndarray, conf: np.ndarray, row_ids: np.ndarray, match: np.ndarray, xpos: np.ndarray,
          score: np.ndarray, code: np.ndarray, link: np.ndarray, boundary_x: np.ndarray, dark: np.ndarray,
          edge_keys: np.ndarray, extend: float) -> None:
    """Dense projector columns from the linked matched edges (compacted to the left of each row).

    Between two linked edges the column is interpolated linearly in camera x; a run is extended
    by one stripe's width beyond its first and last edge (but not past another detected edge,
    ``edge_keys`` = row * 4W + x of every edge, sorted), over pixels that see some light (not into
    shadow or background). Between two matched edges even a black stripe is filled.
    """
    w = px.shape[1]
    rr, jj = np.nonzero(link)                   # segment from edge jj-1 to edge jj of row rr
    if len(rr) == 0:
        return
    x0, x1 = xpos[rr, jj - 1], xpos[rr, jj]
    t0, t1 = match[rr, jj - 1], match[rr, jj]
    p0, p1 = boundary_x[t0], boundary_x[t1]
    slope = (p1 - p0) / (x1 - x0)
    stripe_cam = (x1 - x0) / (t1 - t0)
    first = ~link[rr, jj - 1]
    last = np.ones(len(rr), bool)
    last[:-1] = ~((rr[1:] == rr[:-1]) & (jj[1:] == jj[:-1] + 1))
    # Extensions stop at the nearest other detected edge (the far side of that stripe, or an
    # occlusion boundary).
    key = row_ids[rr].astype(np.float64) * (4 * w)
    before = np.searchsorted(edge_keys, key + x0 - 0.5) - 1
    after = np.searchsorted(edge_keys, key + x1 + 0.5)
    prev_edge = np.where((before >= 0) & (edge_keys[np.maximum(before, 0)] >= key - 1),
                         edge_keys[np.maximum(before, 0)] - key, -np.inf)
    next_edge = np.where(after < len(edge_keys), edge_keys[np.minimum(after, len(edge_keys) - 1)] - key, np.inf)
    next_edge = np.where(next_edge < 2 * w, next_edge, np.inf)
    lo = np.where(first, np.maximum(x0 - extend * stripe_cam, prev_edge + 0.5), x0)
    hi = np.where(last, np.minimum(x1 + extend * stripe_cam, next_edge - 0.5), x1)
    a = np.clip(np.ceil(lo), 0, w - 1).astype(np.int64)
    b = np.clip(np.floor(hi), -1, w - 1).astype(np.int64)
    n = np.maximum(b - a + 1, 0)
    seg = np.repeat(np.arange(len(rr)), n)
    xs = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + a[seg])
    rows = row_ids[rr[seg]]
    inside = (xs >= x0[seg]) & (xs <= x1[seg])
    keep = inside | ~dark[rows, xs]
    seg, xs, rows = seg[keep], xs[keep], rows[keep]
    px[rows, xs] = (p0[seg] + (xs - x0[seg]) * slope[seg]).astype(np.float32)
    s0 = score[rr, jj - 1, code[t0]]
    s1 = score[rr, jj, code[t1]]
    # Chain-voted matches may score below 0 on their own colours: still decoded, low confidence.
    conf[rows, xs] = np.maximum(np.minimum(s0, s1), 0.01)[seg]


def _compact(match: np.ndarray) -> np.ndarray:
    """The per-row order that puts matched slots first (stably, so still left to right)."""
    return np.argsort(match < 0, axis=1, kind="stable")


def decode_colour_stripes(image: np.ndarray, sequence: ColourStripeSequence, *,
                          options: ColourDecodeOptions = ColourDecodeOptions()) -> ColourStripeDecoding:
    """Decode one RGB camera frame of a :class:`ColourStripeSequence` into projector columns.

    Parameters
    ----------
    image : (H, W, 3) uint8 or uint16 RGB frame
    sequence : ColourStripeSequence
    options : ColourDecodeOptions

    Returns
    -------
    ColourStripeDecoding
    """
    img = to_linear(image, 1.0 / options.camera_gamma)
    h, w = img.shape[:2]
    rows, xs, _ = detect_edges(img, blur_px=options.blur_px, channel_floor=options.channel_floor,
                               dark_level=options.dark_level, edge_threshold=options.edge_threshold)
    n_edges = len(rows)
    px = np.full((h, w), np.nan, np.float32)
    conf = np.zeros((h, w), np.float32)
    if n_edges == 0:
        empty = np.zeros(0, np.int64)
        return ColourStripeDecoding(px, conf, 0, 0, empty, empty.astype(np.float64), empty)
    change, reliable = colour_changes(img, rows, xs, stripe_px=sequence.stripe_px, margin_px=options.margin_px,
                                      level_window_px=options.level_window_px,
                                      channel_floor=options.channel_floor, dark_level=options.dark_level)
    transitions = sequence.transitions
    s_codes, code = transition_scores(change, reliable, transitions, options.tau)
    s_flat = s_codes[:, code]                           # (E, T)

    # Pack edges per row into (R, M) slots.
    row_ids, start, counts = np.unique(rows, return_index=True, return_counts=True)
    m = int(counts.max())
    slot = np.arange(n_edges) - np.repeat(start, counts)
    ridx = np.repeat(np.arange(len(row_ids)), counts)
    score = np.full((len(row_ids), m, s_codes.shape[1]), -np.inf, np.float32)
    score[ridx, slot] = s_codes
    xpos = np.full((len(row_ids), m), np.nan)
    xpos[ridx, slot] = xs
    present = np.zeros((len(row_ids), m), bool)
    present[ridx, slot] = True
    runs = {"max_gap": options.max_gap, "min_stripe_px": options.min_stripe_px}

    match = np.full((len(row_ids), m), -1, np.int64)
    for _ in range(options.passes):
        free_tr = np.ones((len(row_ids), len(transitions)), bool)
        rr, jj = np.nonzero(match >= 0)
        free_tr[rr, match[rr, jj]] = False
        found = dp_match_rows(score, code, present & (match < 0), free_tr, options.min_score,
                              options.skip_cost)
        new = (found >= 0) & (match < 0)
        if not new.any():
            break
        match[new] = found[new]
        # Matches outside runs are released before the next pass (their edges and transitions
        # may belong to a segment the ordering constraint kept out of this one).
        match = filter_runs(match, xpos, min_run=options.min_run, **runs)

    # Along the stripes: chain votes and run growing; a chain-voted edge needs one linked neighbour.
    chain = edge_chains(rows, xs, change, reliable) if options.chain_support > 0 else None
    for _ in range(options.chain_rounds):
        flat = match[ridx, slot]
        if chain is not None:
            flat = chain_vote(flat, chain, rows, s_flat, min_support=options.chain_support,
                              min_purity=options.chain_purity, min_score=options.chain_min_score)
        if options.grow_steps > 0:
            flat = grow_runs(flat, rows, xs, s_flat, steps=options.grow_steps, min_score=options.chain_min_score)
        match = np.full_like(match, -1)
        match[ridx, slot] = flat
        match = filter_runs(match, xpos, min_run=2, **runs)
    if options.spacing_ratio > 0:
        order = _compact(match)
        compact = spacing_check(np.take_along_axis(match, order, axis=1),
                                np.take_along_axis(xpos, order, axis=1), options.spacing_ratio)
        np.put_along_axis(match, order, compact, axis=1)
        match = filter_runs(match, xpos, min_run=2, **runs)

    order = _compact(match)
    brightest = channel_max(img)
    match_c = np.take_along_axis(match, order, axis=1)
    xpos_c = np.take_along_axis(xpos, order, axis=1)
    score_c = np.take_along_axis(score, order[:, :, None], axis=1)
    link = run_links(match_c, xpos_c, options.max_gap, options.min_stripe_px)
    if options.edge_smooth_rows > 0:
        rr, jj = np.nonzero(match_c >= 0)
        xpos_c[rr, jj] = smooth_edges(row_ids[rr], match_c[rr, jj], xpos_c[rr, jj], (h, len(transitions)),
                                      half_rows=options.edge_smooth_rows, tolerance_px=options.edge_smooth_tolerance_px)
    _fill(px, conf, row_ids, match_c, xpos_c, score_c, code, link, sequence.boundary_x,
          brightest < options.dark_level, rows.astype(np.float64) * (4 * w) + xs, options.extend_stripes)
    if options.vertical_tolerance_px > 0:
        vertical_check(px, conf, options.vertical_tolerance_px)
    if options.fill_rows > 0:
        vertical_fill(px, conf, brightest >= options.dark_level, options.fill_rows,
                      options.fill_tolerance_px)
    edge_t = match[ridx, slot]
    n_matched = int((edge_t >= 0).sum())
    log.debug("colour stripes: %d edges, %d matched", n_edges, n_matched)
    return ColourStripeDecoding(px, conf, n_edges, n_matched, rows.astype(np.int64), xs, edge_t)
