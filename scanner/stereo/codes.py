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
    lr_max_diff: float = 1.0


def _one_way(u_ref, v_ref, u_other, v_other, min_disp, max_disp, sign, options):
    """Sub-pixel matches of the reference view's codes in the other view: ``x_other = x - sign * d``."""
    h, w = u_ref.shape
    best_d = np.full((h, w), np.nan, np.float32)
    best_cost = np.full((h, w), np.inf, np.float32)
    cols = np.arange(w)
    ok_ref = np.isfinite(u_ref)
    use_rows = v_ref is not None and v_other is not None
    for d in range(min_disp - 1, max_disp + 1):
        xo = cols - sign * d                              # the other view's pixel left of the match
        lo = np.clip(xo, 0, w - 2)
        inside = (xo >= 0) & (xo <= w - 2)
        u0, u1 = u_other[:, lo], u_other[:, lo + 1]
        step = u1 - u0
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (u_ref - u0) / step
            good = (inside[None, :] & ok_ref & np.isfinite(step) & (np.abs(step) < options.max_code_step)
                    & (np.abs(step) > 1e-6) & (t >= 0) & (t < 1))
        if not good.any():
            continue
        x_match = xo + np.where(good, t, 0.0)
        disp = sign * (cols[None, :] - x_match)
        cost = np.zeros((h, w), np.float32)
        if use_rows:
            vo = v_other[:, lo] * (1 - t) + v_other[:, lo + 1] * t
            with np.errstate(invalid="ignore"):
                dv = np.abs(vo - v_ref)
                good &= ~(dv > options.max_row_code_diff)     # NaN (no row code) does not reject
            cost = np.where(np.isfinite(dv), dv, 0.0).astype(np.float32)
        good &= (disp >= min_disp) & (disp < max_disp)
        better = good & (cost < best_cost)
        best_d[better] = disp[better]
        best_cost[better] = cost[better]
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
