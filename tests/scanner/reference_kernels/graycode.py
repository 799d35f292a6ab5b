"""Today's (before issue 16) Gray-code decoder: numpy and OpenCV per bit plane, strips in two threads."""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

from calibration.errors import ScannerError
from scanner.decoding.graycode import GrayCodeDecoding, GrayCodeSequence, GrayDecodeOptions
from scanner.decoding.robust import mixed_pixel_mask


def _threshold_scale(white: np.ndarray, dtype) -> float:
    """Factor from 8-bit grey levels to the frames' levels (uint16: by the white frame's bit depth)."""
    if dtype != np.uint16:
        return 1.0
    top = float(np.percentile(np.asarray(white)[::4, ::4], 99.9))
    bits = next((b for b in (10, 12, 14) if top < (1 << b)), 16)
    return ((1 << bits) - 1) / 255.0


def decode_gray_code(frames: np.ndarray | list[np.ndarray], sequence: GrayCodeSequence, *,
                     options: GrayDecodeOptions | None = None) -> GrayCodeDecoding:
    """Decode camera frames of a Gray-code sequence into projector coordinates.

    Parameters
    ----------
    frames : (N, H, W) array or list of (H, W) arrays
        Grey uint8 or uint16 camera images, one per pattern of ``sequence``, in
        its order; or float32 images in grey levels of 8-bit images (e.g. merged
        exposures, :func:`scanner.decoding.robust.merge_exposures`).
    sequence : GrayCodeSequence
    options : GrayDecodeOptions

    Returns
    -------
    GrayCodeDecoding

    Raises
    ------
    ScannerError
        If the number, shape or type of the frames does not fit the sequence.
    """
    if len(frames) != len(sequence):
        raise ScannerError(f"Gray-code decoding needs {len(sequence)} frames for this projector, "
                           f"got {len(frames)}; capture the whole sequence")
    first = np.asarray(frames[0])
    if first.ndim != 2 or first.dtype not in (np.uint8, np.uint16, np.float32):
        raise ScannerError(f"Gray-code frames must be grey uint8, uint16 or float32 images, got {first.dtype} "
                           f"of shape {first.shape}; convert colour frames to grey first")
    shape, dtype = first.shape, first.dtype
    for f in frames:
        if f.shape != shape or f.dtype != dtype:
            raise ScannerError("Gray-code frames differ in size or type; all must come from one camera")
    scale = _threshold_scale(frames[[spec.name for spec in sequence.specs].index("white")], dtype)
    by_name = {s.name: i for i, s in enumerate(sequence.specs)}
    axes = []
    for axis, n in (("col", sequence.width), ("row", sequence.height)):
        bits = sorted((s for s in sequence.specs if s.axis == axis and not s.inverted), key=lambda s: -s.bit)
        axes.append((axis, n, [(by_name[s.name], by_name[s.name + "_inv"]) for s in bits]))
    h = shape[0]
    options = options or GrayDecodeOptions()
    res = GrayCodeDecoding(
        column=np.empty(shape, np.int16), row=np.full(shape, -1, np.int16),
        column_valid=np.empty(shape, bool), row_valid=np.zeros(shape, bool), lit=np.empty(shape, bool),
        modulation=np.empty(shape, dtype), column_contrast=np.empty(shape, dtype),
        row_contrast=np.zeros(shape, dtype))
    frames = [np.asarray(f) for f in frames]
    white, black = by_name["white"], by_name["black"]

    def strip(r0: int) -> None:
        rows = slice(r0, min(r0 + _STRIP_ROWS, h))
        _decode_rows([f[rows] for f in frames], white, black, axes, options, scale, res, rows,
                     sequence.xor_base_bit)

    starts = range(0, h, _STRIP_ROWS)
    if len(starts) > 1 and _WORKERS > 1:
        with ThreadPoolExecutor(_WORKERS) as pool:
            list(pool.map(strip, starts))
    else:
        for r0 in starts:
            strip(r0)
    if options.min_neighbour_modulation_fraction is not None:
        mixed = ~mixed_pixel_mask(frames[white], frames[black], fraction=options.min_neighbour_modulation_fraction)
        for coord, valid in ((res.column, res.column_valid), (res.row, res.row_valid)):
            valid[mixed] = False
            coord[mixed] = -1
    return res


# Strips of rows keep every intermediate image in the CPU cache; the OpenCV and numpy calls
# release the GIL, so strips run in parallel threads.
_STRIP_ROWS = 256
_WORKERS = min(2, os.cpu_count() or 1)
# A pixel whose darker reading of some bit's pattern/inverse pair lies more than this
# fraction of the modulation above black gets light that does not follow the pattern.
_OFF_TOLERANCE = 0.85


def _decode_rows(frames: list[np.ndarray], white_i: int, black_i: int, axes, options: GrayDecodeOptions,
                 scale: float, res: GrayCodeDecoding, rows: slice, xor_base_bit: int | None = None) -> None:
    """Decode one strip of rows into ``res`` (see :func:`decode_gray_code`)."""
    white, black = frames[white_i], frames[black_i]
    dtype = white.dtype
    shape = white.shape
    modulation = cv2.subtract(white, black)  # saturating
    lit = cv2.compare(modulation, options.min_modulation * scale, cv2.CMP_GE)  # 0/255 masks below
    if options.saturation_level is not None and dtype.kind == "u":
        cv2.min(lit, cv2.compare(white, options.saturation_level * scale, cv2.CMP_LT), dst=lit)
    # Per-pixel bit threshold: max(absolute, fraction of modulation).
    thr = np.maximum(cv2.multiply(modulation, options.min_bit_contrast_fraction),
                     dtype.type(math.ceil(options.min_bit_contrast * scale)))
    # A pattern and its inverse light a pixel in turn: the darker of the two readings stays near
    # the black frame, and rises to at most ~0.75 of the modulation above it for a half-lit pixel
    # next to a stripe edge (0.5 linear through a gamma-2.2 camera: 0.73). More means light that
    # does not follow the pattern (interreflection, subsurface scattering, motion).
    off_max = cv2.add(black, cv2.multiply(modulation, _OFF_TOLERANCE))
    res.lit[rows] = lit > 0
    res.modulation[rows] = modulation
    top = np.iinfo(dtype).max if dtype.kind == "u" else np.finfo(dtype).max
    for axis, n, pairs in axes:
        if not pairs:
            continue
        nbits = len(pairs)
        # The Gray code is gathered in bytes (same-type uint8 additions are the fast path):
        # bit b goes to byte b // 8, and each byte's bits arrive most significant first.
        code_bytes = [np.zeros(shape, np.uint8) for _ in range((nbits + 7) // 8)]
        weakest = np.full(shape, top, dtype)    # smallest |pattern - inverse| over the bits
        second = np.full(shape, top, dtype)     # second smallest
        off = np.zeros(shape, dtype)            # brightest "off" reading over the bits
        for k, (pos_i, neg_i) in enumerate(pairs):    # most significant bit first
            pos, neg = frames[pos_i], frames[neg_i]
            byte = code_bytes[(nbits - 1 - k) // 8]
            np.add(byte, byte, out=byte)
            np.add(byte, np.greater(pos, neg).view(np.uint8), out=byte)
            contrast = cv2.absdiff(pos, neg)
            cv2.min(second, cv2.max(weakest, contrast), dst=second)
            cv2.min(weakest, contrast, dst=weakest)
            cv2.max(off, cv2.min(pos, neg), dst=off)
        gray = code_bytes[0].astype(np.uint16 if nbits <= 16 else np.uint32)
        for i, b in enumerate(code_bytes[1:], start=1):
            gray |= b.astype(gray.dtype) << (8 * i)
        if xor_base_bit is not None:
            # XOR codes: bits above the base were projected XORed with it.
            above = ((1 << nbits) - 1) & ~((1 << (xor_base_bit + 1)) - 1)
            gray ^= ((gray >> xor_base_bit) & 1) * gray.dtype.type(above)
        # Gray to binary: b = g ^ (g >> 1) ^ (g >> 2) ^ ..., as a parallel prefix.
        shift = 1
        while shift < nbits:
            gray ^= gray >> shift
            shift *= 2
        # One weak bit is allowed: next to a stripe boundary exactly one Gray bit is ambiguous, and
        # either reading is the right column or its neighbour (the sub-pixel stage then uses that
        # bit's zero crossing). Two weak bits mean the code cannot be trusted.
        ok = cv2.min(lit, cv2.compare(second, thr, cv2.CMP_GE))
        cv2.min(ok, cv2.compare(off, off_max, cv2.CMP_LE), dst=ok)
        if n < (1 << nbits):
            cv2.min(ok, cv2.compare(gray, n, cv2.CMP_LT), dst=ok)
        valid = ok > 0
        coord = gray.view(np.int16) if gray.dtype == np.uint16 else gray.astype(np.int16)
        coord[~valid] = -1
        if axis == "col":
            res.column[rows], res.column_valid[rows], res.column_contrast[rows] = coord, valid, second
        else:
            res.row[rows], res.row_valid[rows], res.row_contrast[rows] = coord, valid, second
