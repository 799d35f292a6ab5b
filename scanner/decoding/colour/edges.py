"""Colour edges of one frame for the colour-stripe decoder (:mod:`scanner.decoding.colour.decode`).

- :func:`to_linear`: undo the camera's gamma;
- :func:`detect_edges`: sub-pixel stripe edges along the rows, on gradients normalised per channel;
- :func:`colour_changes`: each edge's relative change per channel, against the surface's own level;
- :func:`transition_scores`: how well each edge's change fits each projected transition.
"""

from __future__ import annotations

import cv2
import numpy as np


def to_linear(image: np.ndarray, gamma: float) -> np.ndarray:
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"colour stripes need an (H, W, 3) RGB frame, got shape {image.shape}; "
                         f"capture with a colour camera")
    if image.dtype in (np.uint8, np.uint16):
        levels = 256 if image.dtype == np.uint8 else 65536
        lut = (np.arange(levels, dtype=np.float64) / (levels - 1)) ** gamma
        return lut.astype(np.float32)[image]
    return np.clip(image.astype(np.float32), 0, None) ** np.float32(gamma)


def channel_max(img: np.ndarray) -> np.ndarray:
    """(H, W) largest of the 3 channels (``max(axis=2)`` is several times slower on a length-3 axis)."""
    return np.maximum(np.maximum(img[..., 0], img[..., 1]), img[..., 2])


def detect_edges(img: np.ndarray, *, blur_px: float, channel_floor: float, dark_level: float,
                 edge_threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edge rows, sub-pixel x and strength, sorted by row then x.

    Each channel's gradient is divided by that channel's local maximum (a running maximum over a
    few pixels, so the divisor is flat across the edge and does not shift it), so a transition of
    one channel against a bright white neighbour counts as much as a change of all three; channels
    darker than ``channel_floor`` of the brightest (or than ``dark_level``) are not amplified.
    Edges are the local maxima of the largest normalised channel gradient.
    """
    smooth = cv2.GaussianBlur(img, (0, 0), sigmaX=blur_px, sigmaY=0.5) if blur_px > 0 else img
    local_max = cv2.dilate(smooth, np.ones((1, 7), np.uint8))
    floor = np.maximum(channel_floor * channel_max(local_max)[:, :, None], dark_level)
    weight = 1.0 / np.maximum(local_max, floor)
    grad = np.zeros(smooth.shape[:2], np.float32)
    d = np.abs(smooth[:, 2:] - smooth[:, :-2]) * 0.5
    grad[:, 1:-1] = channel_max(d * weight[:, 1:-1])
    c = grad[:, 1:-1]
    peak = (c > grad[:, :-2]) & (c >= grad[:, 2:]) & (c > edge_threshold)
    rows, cols = np.nonzero(peak)
    cols = cols + 1
    # Sub-pixel: a parabola through the gradient at the peak and its two neighbours, all three
    # weighted with the peak's own channel weights (the running maximum still rises across the
    # edge's bright half, and weighting each sample with its own would pull the peak darkwards).
    # Only the channels that change here (a neighbouring edge's channel would skew the parabola).
    wc = weight[rows, cols]                                          # (E, 3)
    at_peak = d[rows, cols - 1] * wc
    wc = np.where(at_peak >= 0.5 * at_peak.max(axis=1, keepdims=True), wc, 0.0)
    g0, g1, g2 = ((d[rows, np.clip(cols + k - 1, 0, d.shape[1] - 1)] * wc).sum(axis=1) for k in (-1, 0, 1))
    denom = g0 - 2 * g1 + g2
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = np.where(denom < 0, 0.5 * (g0 - g2) / denom, 0.0)
    return rows, cols + np.clip(offset, -0.5, 0.5), grad[rows, cols]


def _segment_means(csum: np.ndarray, rows: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """Mean colour of pixels with integer x in [x0, x1] on each row (at least the pixel nearest x0).

    ``csum`` (H, W + 1, 3) is the frame's cumulative sum along x, with a zero column first.
    """
    w = csum.shape[1] - 1
    a = np.clip(np.ceil(x0).astype(np.int64), 0, w - 1)
    b = np.clip(np.floor(x1).astype(np.int64), 0, w - 1)
    b = np.maximum(a, b)
    return ((csum[rows, b + 1] - csum[rows, a]) / (b - a + 1)[:, None]).astype(np.float32)


def colour_changes(img: np.ndarray, rows: np.ndarray, xs: np.ndarray, *, stripe_px: int, margin_px: float,
                   level_window_px: float, channel_floor: float,
                   dark_level: float) -> tuple[np.ndarray, np.ndarray]:
    """Per edge, each channel's relative change across it (E, 3) and whether that channel is reliable (E, 3)."""
    w = img.shape[1]
    # Neighbouring edges on the same row bound the colour segments (at most 4 stripes' width away).
    same_prev = np.r_[False, rows[1:] == rows[:-1]]
    same_next = np.r_[rows[1:] == rows[:-1], False]
    reach = 4.0 * stripe_px
    x_prev = np.maximum(np.where(same_prev, np.r_[0.0, xs[:-1]], xs - reach), xs - reach)
    x_next = np.minimum(np.where(same_next, np.r_[xs[1:], 0.0], xs + reach), xs + reach)
    mg = margin_px
    csum = np.zeros((img.shape[0], w + 1, 3), np.float64)
    np.cumsum(img, axis=1, out=csum[:, 1:])
    left = _segment_means(csum, rows, np.maximum(x_prev + mg, xs - reach), xs - mg)
    right = _segment_means(csum, rows, xs + mg, np.minimum(x_next - mg, xs + reach))
    # Each channel's change is relative to that channel's level on this surface: the brightest the
    # channel gets within a few stripes (the surface's albedo in that channel times the light), so
    # a channel the surface reflects weakly still tells on from off.
    k = int(2 * level_window_px + 1)
    level = cv2.dilate(cv2.GaussianBlur(img, (0, 0), 1.0), np.ones((1, k), np.uint8))
    xi = np.clip(np.round(xs).astype(np.int64), 0, w - 1)
    surface = np.maximum(level[rows, xi], np.maximum(left, right))
    change = (right - left) / np.maximum(surface, 1e-6)
    reliable = (surface >= channel_floor * surface.max(axis=1, keepdims=True)) \
        & (surface >= dark_level)
    return change, reliable


def transition_scores(change: np.ndarray, reliable: np.ndarray, transitions: np.ndarray,
            tau: float) -> tuple[np.ndarray, np.ndarray]:
    """(E, C) score of matching each edge's colour change with each distinct transition code, and
    the (T,) code of each projected transition."""
    codes, inverse = np.unique(transitions, axis=0, return_inverse=True)
    e = change[:, None, :]                         # (E, 1, 3)
    q = codes[None, :, :].astype(np.float32)        # (1, 7, 3)
    flip = np.clip(q * e / tau, -1.0, 1.0)
    still = np.clip(1.0 - np.abs(e) / tau, -1.0, 1.0)
    per_channel = np.where(q != 0, flip, still)
    per_channel = np.where(reliable[:, None, :], per_channel, np.inf)
    s = per_channel.min(axis=2)
    # An edge must show at least one reliable flip that the transition also has: an edge whose
    # reliable channels all stay would otherwise match every transition that keeps them.
    has_flip = ((q != 0) & reliable[:, None, :]).any(axis=2)
    s[~(has_flip & np.isfinite(s))] = -1.0
    return s.astype(np.float32), inverse.ravel()

