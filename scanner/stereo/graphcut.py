"""Energy minimisation by graph cuts: alpha-expansion (Boykov, Veksler & Zabih 2001), the seeds'
global method, for small images and as a reference.

The energy is ``sum_p D_p(d_p) + sum_{p~q} w_pq min(|d_p - d_q|, T)``: a normalised census window
cost per pixel and disparity, and a truncated-linear smoothness term (a metric, so every
expansion move is a submodular binary problem) between 4-neighbours, weaker across intensity
edges. Each expansion move "every pixel keeps its label or switches to alpha" is solved exactly
by one max-flow/min-cut (PyMaxflow, the Boykov-Kolmogorov algorithm); sweeping alpha over every
disparity a few times gives a strong local minimum within a known factor of the global one.
Graph construction is vectorised; one cut of a 384x288 grid takes tens of milliseconds, a
whole Tsukuba run a few seconds per sweep.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from calibration.errors import ScannerError
from scanner.stereo import refine
from scanner.stereo.costs import box_sum, cost_volume
from scanner.stereo.disparity import DisparityMap, check_pair, check_range

#: Largest image (pixels) the graph-cut matcher takes: it is the slow reference method.
MAX_PIXELS = 600_000


@dataclass(frozen=True)
class GraphCutOptions:
    """Options of :func:`match`.

    Attributes
    ----------
    smoothness : float
        Weight ``lambda`` of the smoothness term (data costs are normalised to 0..1).
    truncation : float
        ``T`` of the truncated-linear smoothness (disparity levels).
    edge_threshold, edge_factor : float
        Between neighbours differing by more than ``edge_threshold`` grey levels the weight is
        ``lambda / edge_factor``.
    sweeps : int
        Passes over all disparities.
    census_window, window : (int, int)
        Census signature window and the window its distances are averaged over.
    lr_max_diff : float
        Also label the right view and reject inconsistent pixels (negative: no check).
    """

    smoothness: float = 0.08
    truncation: float = 2.0
    edge_threshold: float = 8.0
    edge_factor: float = 2.0
    sweeps: int = 2
    census_window: tuple[int, int] = (5, 7)
    window: tuple[int, int] = (3, 3)
    lr_max_diff: float = -1.0


def _pairs(h: int, w: int):
    ids = np.arange(h * w).reshape(h, w)
    return (np.concatenate([ids[:, :-1].ravel(), ids[:-1, :].ravel()]),
            np.concatenate([ids[:, 1:].ravel(), ids[1:, :].ravel()]))


def expansion(data: np.ndarray, weights: np.ndarray, p: np.ndarray, q: np.ndarray, *, truncation: float,
              sweeps: int, init: np.ndarray | None = None) -> tuple[np.ndarray, list[float]]:
    """Alpha-expansion on a data cost (N, L), pairs ``p``-``q`` with ``weights``; returns the labels
    (N,) and the energy after each sweep."""
    import maxflow

    n, levels = data.shape
    labels = np.argmin(data, axis=1) if init is None else init.copy()
    node = np.arange(n)

    def smooth(a, b):
        return np.minimum(np.abs(a - b), truncation).astype(np.float64)

    def energy(lab):
        return float(data[node, lab].sum() + (weights * smooth(lab[p], lab[q])).sum())

    history = [energy(labels)]
    for _ in range(sweeps):
        for alpha in range(levels):
            fp, fq = labels[p], labels[q]
            a_ = weights * smooth(fp, fq)
            b_ = weights * smooth(fp, alpha)
            c_ = weights * smooth(alpha, fq)
            u0 = data[node, labels].astype(np.float64)
            u1 = data[:, alpha].astype(np.float64).copy()
            np.add.at(u1, p, c_ - a_)
            np.add.at(u1, q, -c_)
            cap = np.maximum(b_ + c_ - a_, 0.0)
            g = maxflow.Graph[float](n, len(p))
            g.add_nodes(n)
            g.add_edges(p.astype(np.int32), q.astype(np.int32), cap, np.zeros_like(cap))
            shift = np.minimum(u0, u1)
            g.add_grid_tedges(node, u1 - shift, u0 - shift)
            g.maxflow()
            switch = g.get_grid_segments(node)
            if switch.any():
                proposal = np.where(switch, alpha, labels)
                if energy(proposal) <= energy(labels) + 1e-9:
                    labels = proposal
        history.append(energy(labels))
        if history[-1] >= history[-2] - 1e-9:
            break
    return labels, history


def _data_cost(a, b, min_disp, levels, options):
    bits = options.census_window[0] * options.census_window[1] - 1
    raw = cost_volume(a, b, cost="census", min_disp=min_disp, levels=levels, census_window=options.census_window)
    wh, ww = options.window
    return box_sum(raw, wh // 2, ww // 2) / np.float32(bits * wh * ww)


def _label(a, b, min_disp, levels, options):
    h, w = a.shape
    data = _data_cost(a, b, min_disp, levels, options)
    p, q = _pairs(h, w)
    diff = np.abs(a.ravel()[p] - a.ravel()[q])
    weights = np.where(diff > options.edge_threshold, options.smoothness / options.edge_factor, options.smoothness)
    labels, history = expansion(data.reshape(levels, -1).T, weights, p, q, truncation=options.truncation,
                                sweeps=options.sweeps)
    return labels.reshape(h, w), data, history


def match(left, right, *, min_disp: int = 0, max_disp: int = 64,
          options: GraphCutOptions = GraphCutOptions()) -> DisparityMap:
    """Alpha-expansion stereo of a (small) rectified pair; disparities refined by a parabola through the
    data costs."""
    a, b = check_pair(left, right)
    min_disp, max_disp = check_range(min_disp, max_disp, a.shape[1])
    if a.size > MAX_PIXELS:
        raise ScannerError(f"the graph-cut matcher takes images up to {MAX_PIXELS} pixels ({a.shape[1]}x{a.shape[0]} "
                           f"given); downscale the pair or use --method sgm")
    levels = max_disp - min_disp
    t = time.perf_counter()
    labels, data, history = _label(a, b, min_disp, levels, options)
    disp, _, _ = refine.winners(_around(data, labels), min_disp, subpixel="parabola")
    disp = np.where(np.abs(disp - (labels + min_disp)) <= 0.5, disp, labels + min_disp).astype(np.float32)
    confidence = np.ones(disp.shape, np.float32)
    if options.lr_max_diff >= 0:
        rl, _, _ = _label(b[:, ::-1].copy(), a[:, ::-1].copy(), min_disp, levels, options)
        right = (rl[:, ::-1] + min_disp).astype(np.float32)
        disp, _ = refine.lr_check(disp, right, float(options.lr_max_diff))
        confidence = np.where(np.isfinite(disp), 1.0, 0.0).astype(np.float32)
    return DisparityMap(disp, confidence, min_disp, max_disp, None,
                        {"graphcut": time.perf_counter() - t, "energy": history[-1]})


def _around(data: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The data cost with every level except the chosen label and its neighbours made large, so that the
    sub-pixel fit happens around the graph-cut label."""
    levels = data.shape[0]
    k = np.arange(levels)[:, None, None]
    far = np.abs(k - labels[None]) > 1
    return np.where(far, np.float32(1e6), data)
