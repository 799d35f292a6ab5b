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

The search for edges and the interpolation between them is one compiled pass
per camera row (columns) or column (rows). Why numba: with arrays it took
gathers of every edge's frames, two running scans and a fancy-indexed lookup
per pixel, about 0.24 s a 1280x1024 view; a loop along each line does it in one
read of the line (``cache=True``: compiled once per machine). The arithmetic is
the array version's, float32 for float32, so the coordinates are the same bit
for bit (``tests/scanner/test_kernels_reference.py``).
"""

from __future__ import annotations

import numba
import numpy as np

from scanner.decoding.graycode import GrayCodeSequence


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _refine_lines(coord, valid, frames, table, out, refined, step):
    """Refine stripe indices along axis 1 of (L, P) arrays (see :func:`refine_stripes`).

    ``step``: projector pixels per stripe (``coord`` is each stripe's first index).

    ``frames`` is (N, L, P); ``table[bit]`` holds the frame indices of that bit's pattern and
    inverse. Writes ``out`` (float32, NaN where invalid) and ``refined``.
    """
    lines, n = coord.shape
    edge_pos = np.empty(max(n - 1, 1), np.float32)
    edge_val = np.empty(max(n - 1, 1), np.float32)
    left = np.empty(n, np.int64)
    right = np.empty(n, np.int64)
    for line in range(lines):
        # Edges: neighbours one stripe apart, where that bit's pattern-minus-inverse crosses zero.
        for i in range(n - 1):
            edge_pos[i] = np.nan
            edge_val[i] = np.nan
            if not (valid[line, i] and valid[line, i + 1]):
                continue
            c0 = np.int64(coord[line, i])
            c1 = np.int64(coord[line, i + 1])
            if abs(c1 - c0) != step:
                continue
            hi = max(c0, c1)
            bit = 0
            while (hi >> bit) & 1 == 0:
                bit += 1
            pos, neg = table[bit, 0], table[bit, 1]
            d0 = np.float32(frames[pos, line, i]) - np.float32(frames[neg, line, i])
            d1 = np.float32(frames[pos, line, i + 1]) - np.float32(frames[neg, line, i + 1])
            denom = d0 - d1
            frac = d0 / denom if abs(denom) > 0 else np.float32(0.5)
            if frac >= 0 and frac <= 1:
                edge_pos[i] = np.float32(np.float64(i) + np.float64(frac))
                edge_val[i] = np.float32(np.float64(hi) - 0.5)
        # The nearest edge strictly before each pixel and the nearest at or after it.
        last = -1
        for x in range(n):
            left[x] = last
            if x < n - 1 and not np.isnan(edge_pos[x]):
                last = x
        nxt = n
        for x in range(n - 1, -1, -1):
            if x < n - 1 and not np.isnan(edge_pos[x]):
                nxt = x
            right[x] = nxt
        for x in range(n):
            c = np.float32(coord[line, x])
            both = False
            if valid[line, x] and left[x] >= 0 and right[x] < n - 1:
                el, vl = edge_pos[left[x]], edge_val[left[x]]
                er, vr = edge_pos[right[x]], edge_val[right[x]]
                # The stripe [c, c + step) has its edges at c - 0.5 and c + step - 0.5 (either left).
                lo, up = c - np.float32(0.5), c + np.float32(step - 0.5)
                both = ((vl == lo and vr == up) or (vl == up and vr == lo)) and er > el
                if both:
                    c = vl + (np.float32(x) - el) / (er - el) * (vr - vl)
            if not both and step > 1:
                c = c + np.float32(0.5 * (step - 1))       # the stripe's centre
            out[line, x] = c if valid[line, x] else np.nan
            refined[line, x] = both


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
    if isinstance(frames, np.ndarray) and frames.ndim == 3:
        stack = frames
        table = np.array([(by_name[f"{axis}_bit{b}"], by_name[f"{axis}_bit{b}_inv"]) for b in bits], np.int64)
        table = table.reshape(-1, 2)     # (0, 2) when the sequence has no bits on this axis (rows = false)
    else:                               # a list: only the needed frames, stacked
        names = [n for b in bits for n in (f"{axis}_bit{b}", f"{axis}_bit{b}_inv")]
        stack = np.stack([np.asarray(frames[by_name[n]]) for n in names])
        table = np.arange(len(names), dtype=np.int64).reshape(-1, 2)
    if bits != list(range(len(bits))):
        raise ValueError(f"the sequence's {axis} bits are not 0..{len(bits) - 1}")
    out = np.empty(coord.shape, np.float32)
    refined = np.empty(coord.shape, bool)
    if axis == "col":
        _refine_lines(coord, valid, stack, table, out, refined, int(step))
    else:                               # rows are refined along camera columns: transposed views
        _refine_lines(coord.T, valid.T, stack.transpose(0, 2, 1), table, out.T, refined.T, int(step))
    return out, refined
