"""The bit-plane loop of the Gray-code decoder, compiled: every pattern/inverse pair read once.

:func:`scanner.decoding.graycode.decode_gray_code` prepares, per strip of rows
and with OpenCV, what depends on the white and black frames only (the lit
mask, the per-pixel bit threshold, the highest plausible "off" reading); this
kernel then runs over the strip's rows once, and for each row walks the
pattern/inverse pairs most significant bit first, keeping per pixel the Gray
code, the weakest and second weakest ``|pattern - inverse|`` and the brightest
"off" reading in registers, and ends with the Gray-to-binary conversion and
the validity test.

Why numba: in numpy or OpenCV every one of those per-bit steps is a separate
pass over the strip (a comparison, two additions, an absolute difference and
four minima or maxima per bit), so even with strips that stay in the cache the
decoder cost 3x the time of merely copying the frames. A fused per-pixel loop
cannot be written with array primitives; compiled (``nogil``, so the strips
still run in threads; ``cache=True``, so it is compiled once per machine) it
reads each frame row once. The arithmetic is integer or exact (comparisons,
absolute differences, minima), so its results are those of the array version
bit for bit (``tests/scanner/test_kernels_reference.py``).
"""

from __future__ import annotations

import numba
import numpy as np
from numba.extending import overload


def _cast_like(value, like):
    """``value`` in the numba type of ``like`` (keeps uint8 arithmetic in bytes, so it vectorises)."""


@overload(_cast_like)
def _cast_like_impl(value, like):
    kind = like
    return lambda value, like: kind(value)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def decode_axis_rows(frames, r0, r1, pairs, lit, thr, off_max, n, xor_base, top, coord, valid, contrast,
                     lit_out):
    """Decode the Gray code of one axis on rows ``r0:r1`` of ``frames`` (N, H, W).

    Parameters
    ----------
    frames : (N, H, W) array
    r0, r1 : int
        The strip's rows in the frames; ``lit``, ``thr``, ``off_max`` and the
        outputs are the strip's own (row 0 = frame row ``r0``).
    pairs : (B, 2) int64
        Frame indices of (pattern, inverse), most significant bit first (B <= 24).
    lit : (R, W) uint8
        Nonzero where the pixel is lit.
    thr, off_max : (R, W) arrays of the frames' dtype
        Smallest acceptable second weakest contrast; largest acceptable "off" reading.
    n : int
        Number of stripes (codes ``>= n`` are invalid).
    xor_base : int
        XOR codes' base bit, or -1 for the plain Gray code.
    top : scalar of the frames' dtype
        The dtype's largest value (the minima's start).
    coord : (R, W) int16, valid : (R, W) bool, contrast : (R, W) frames' dtype
        Outputs: the projector index (-1 where invalid), its validity and the
        second weakest contrast.
    lit_out : (R, W) bool or (0, 0) bool
        If not empty, receives ``lit != 0``.
    """
    nbits = pairs.shape[0]
    nbytes = (nbits + 7) // 8
    w = frames.shape[2]
    above = np.uint32(((1 << nbits) - 1) & ~((1 << (xor_base + 1)) - 1) if xor_base >= 0 else 0)
    limit = np.uint32(min(n, 1 << 31))
    check_n = n < (1 << nbits)
    # The code is gathered in bytes, as in the array version: bit b goes to byte b // 8, most
    # significant first within each byte; byte arithmetic keeps the loop in 32-lane vectors.
    codes = np.zeros((nbytes, w), np.uint8)
    weakest = np.empty(w, frames.dtype)
    second = np.empty(w, frames.dtype)
    off = np.empty(w, frames.dtype)
    gray = np.empty(w, np.uint32)
    for y in range(r0, r1):
        r = y - r0
        codes[:] = 0
        weakest[:] = top
        second[:] = top
        off[:] = 0
        for k in range(nbits):
            pos = frames[pairs[k, 0], y]
            neg = frames[pairs[k, 1], y]
            byte = codes[(nbits - 1 - k) // 8]
            for x in range(w):
                p = pos[x]
                q = neg[x]
                lo = min(p, q)
                c = _cast_like(max(p, q) - lo, p)
                byte[x] = np.uint8((byte[x] << 1) | np.uint8(p > q))
                wk = weakest[x]
                second[x] = min(second[x], max(wk, c))
                weakest[x] = min(wk, c)
                off[x] = max(off[x], lo)
        # Gray to binary (a parallel prefix XOR) and the validity test, in separate simple loops
        # that vectorise.
        for x in range(w):
            gray[x] = np.uint32(codes[0, x])
        for b in range(1, nbytes):
            for x in range(w):
                gray[x] |= np.uint32(codes[b, x]) << np.uint32(8 * b)
        if xor_base >= 0:
            for x in range(w):
                gray[x] ^= ((gray[x] >> np.uint32(xor_base)) & np.uint32(1)) * above
        shift = 1
        while shift < nbits:
            for x in range(w):
                gray[x] ^= gray[x] >> np.uint32(shift)
            shift *= 2
        for x in range(w):
            ok = (lit[r, x] != 0) & (second[x] >= thr[r, x]) & (off[x] <= off_max[r, x]) & \
                ((gray[x] < limit) | (not check_n))
            valid[r, x] = ok
            coord[r, x] = np.int16(gray[x]) if ok else np.int16(-1)
            contrast[r, x] = second[x]
        if lit_out.size:
            for x in range(w):
                lit_out[r, x] = lit[r, x] != 0


@numba.njit(cache=True, nogil=True, error_model="numpy")
def prepare_rows(white, black, lit_lut, sat_lut, thr_lut, off_lut, modulation, lit, thr, off_max):
    """Per pixel of integer frames: ``white - black`` (saturating), the lit mask, the bit threshold and
    the highest plausible "off" reading, through lookup tables by modulation (and white) that
    OpenCV's own arithmetic filled (so its rounding is kept exactly)."""
    h, w = white.shape
    top = off_lut.shape[0] - 1
    for y in range(h):
        for x in range(w):
            wv = np.int64(white[y, x])
            bv = np.int64(black[y, x])
            m = wv - bv if wv > bv else 0
            modulation[y, x] = m
            lit[y, x] = lit_lut[m] & sat_lut[wv]
            thr[y, x] = thr_lut[m]
            o = bv + np.int64(off_lut[m])
            off_max[y, x] = min(top, o)
