"""Binary-reflected Gray-code structured light: patterns and a vectorised decoder.

The sequence is a white and a black frame, then for the projector's columns
(and rows) one pattern per bit, most significant first, each followed by its
inverse. A camera pixel's bit is read by comparing the pattern with its inverse,
which cancels albedo, ambient light and the projector's response without any
global threshold.

The decoder is written here rather than taken from OpenCV contrib
(``cv2.structured_light.GrayCodePattern``): that one returns no per-pixel
quality, its one-camera decoding is a per-pixel ``getProjPixel`` call (about
6.5 s for a 1280x1024 camera from Python; its C++ stereo ``decode`` costs
about 0.57 s a view), while this one takes about 21 ms (measured by
``benchmarks/gray_decode.py``, 2.8x the time of merely copying the frames).
It works a bit plane at a time on strips of rows that stay in the CPU cache,
in two threads: per bit a comparison, an absolute difference and a few
running minima and maxima, with the Gray-to-binary conversion done once at
the end as a parallel prefix XOR.

Global illumination (interreflections, room light scattered by the object)
adds light that follows a low-frequency pattern and can flip its wide
stripes. The sequence can instead use *XOR codes* (Gupta et al., "Structured
light 3D scanning in the presence of global illumination", CVPR 2011): every
bit above a base bit is projected XORed with the base bit's stripes, so all
patterns are high-frequency and the global light is about equal under a
pattern and its inverse; the decoder XORs the base bit back. Of the usual
remedies this one fits this decoder best: the same frame count, the same
pattern/inverse comparisons and sub-pixel edges (the edge of every bit is
still an edge of its XOR pattern), one extra XOR per pixel. Micro phase
shifting would need its own decoder, and high-frequency direct/global
separation extra frames per view.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from calibration.errors import ScannerError
from scanner.decoding.gray_kernel import decode_axis_rows, prepare_rows
from scanner.decoding.robust import mixed_pixel_mask
from scanner.threads import kernel_threads

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PatternSpec:
    """What one pattern of a sequence encodes."""

    name: str          # e.g. "white", "col_bit3", "col_bit3_inv"
    axis: str | None   # "col", "row", or None for white/black
    bit: int           # bit index, 0 = least significant (-1 for white/black)
    inverted: bool


@dataclass(eq=False)
class GrayCodeSequence:
    """The patterns of a Gray-code sequence for one projector.

    Attributes
    ----------
    width, height : int
        Projector resolution.
    specs : list of PatternSpec
        One entry a pattern, in projection order.
    xor_base_bit : int or None
        XOR codes: bits above this one are projected XORed with it (see the
        module docstring); None for the plain Gray code.
    """

    width: int
    height: int
    specs: list[PatternSpec]
    xor_base_bit: int | None = None

    @property
    def column_bits(self) -> int:
        return bits_for(self.width)

    @property
    def row_bits(self) -> int:
        return bits_for(self.height) if any(s.axis == "row" for s in self.specs) else 0

    def __len__(self) -> int:
        return len(self.specs)

    def image(self, index: int) -> np.ndarray:
        """The (height, width) uint8 image of pattern ``index``."""
        s = self.specs[index]
        if s.axis is None:
            return np.full((self.height, self.width), 255 if s.name == "white" else 0, np.uint8)
        n = self.width if s.axis == "col" else self.height
        idx = np.arange(n)
        code = idx ^ (idx >> 1)
        bit = (code >> s.bit) & 1
        if self.xor_base_bit is not None and s.bit > self.xor_base_bit:
            bit ^= (code >> self.xor_base_bit) & 1
        line = bit.astype(bool) ^ s.inverted
        line = np.where(line, 255, 0).astype(np.uint8)
        if s.axis == "col":
            return np.broadcast_to(line[None, :], (self.height, self.width)).copy()
        return np.broadcast_to(line[:, None], (self.height, self.width)).copy()

    def images(self) -> list[np.ndarray]:
        return [self.image(i) for i in range(len(self))]


def bits_for(n: int) -> int:
    """Number of bits needed to code ``n`` stripes."""
    return max(1, math.ceil(math.log2(n)))


def gray_code_sequence(width: int, height: int, *, rows: bool = True,
                       xor_base_bit: int | None = None) -> GrayCodeSequence:
    """The Gray-code sequence for a ``width`` x ``height`` projector.

    Parameters
    ----------
    width, height : int
        Projector resolution in pixels.
    rows : bool
        Also code the projector rows (needed to triangulate with lens
        distortion and for least-squares intersection).
    xor_base_bit : int or None
        Project XOR codes with this base bit (bit ``b``'s stripes are
        ``2 ** (b + 1)`` pixels wide; choose the base's at least a few camera
        pixels wide); None for the plain Gray code.
    """
    if width < 2 or height < 2:
        raise ValueError(f"projector resolution must be at least 2x2, got {width}x{height}")
    coded = [bits_for(width)] + ([bits_for(height)] if rows else [])
    if xor_base_bit is not None and not 0 <= xor_base_bit < min(coded) - 1:
        raise ValueError(f"xor_base_bit must be a bit below the most significant one, got {xor_base_bit}")
    specs = [PatternSpec("white", None, -1, False), PatternSpec("black", None, -1, False)]
    axes = [("col", width)] + ([("row", height)] if rows else [])
    for axis, n in axes:
        for bit in reversed(range(bits_for(n))):
            specs.append(PatternSpec(f"{axis}_bit{bit}", axis, bit, False))
            specs.append(PatternSpec(f"{axis}_bit{bit}_inv", axis, bit, True))
    return GrayCodeSequence(width, height, specs, xor_base_bit)


@dataclass(eq=False)
class GrayCodeDecoding:
    """Per-pixel result of decoding a Gray-code capture.

    Attributes
    ----------
    column, row : (H, W) int16
        Decoded projector column / row index; -1 where invalid.
    column_valid, row_valid : (H, W) bool
    lit : (H, W) bool
        The projector's white frame is clearly brighter than its black frame
        (not in shadow, not background).
    modulation : (H, W) array of the frames' dtype
        ``white - black`` in grey levels.
    column_contrast, row_contrast : (H, W) array of the frames' dtype
        The second weakest bit's ``|pattern - inverse|`` (the weakest bit is
        the one changing at a nearby stripe boundary).
    column_step, row_step : int
        Projector pixels per decoded stripe: 1, or ``2**k`` when the ``k`` finest bits were
        below the camera's resolution and left out (:attr:`GrayDecodeOptions.min_resolved_fraction`);
        ``column`` is then the first projector column of the pixel's stripe.
    """

    column: np.ndarray
    row: np.ndarray
    column_valid: np.ndarray
    row_valid: np.ndarray
    lit: np.ndarray
    modulation: np.ndarray
    column_contrast: np.ndarray
    row_contrast: np.ndarray
    column_step: int = 1
    row_step: int = 1

    def _margin(self, contrast: np.ndarray) -> np.ndarray:
        m = self.modulation.astype(np.float32)
        return np.minimum(np.divide(contrast, m, out=np.zeros_like(m), where=m > 0), 1.0)

    @property
    def column_margin(self) -> np.ndarray:
        """(H, W) float32 in [0, 1]: column contrast over modulation, a per-pixel decoding confidence."""
        return self._margin(self.column_contrast)

    @property
    def row_margin(self) -> np.ndarray:
        """(H, W) float32 in [0, 1]: row contrast over modulation."""
        return self._margin(self.row_contrast)


@dataclass(frozen=True)
class GrayDecodeOptions:
    """Thresholds of the decoder, in grey levels of 8-bit images.

    For uint16 frames they are scaled to the frames' bit depth, taken from the
    white frame: 10-, 12- and 14-bit sensors deliver values up to 1023, 4095
    or 16383 in 16-bit images.

    Attributes
    ----------
    min_modulation : float
        ``white - black`` below this marks a pixel unlit (shadow, background).
    min_bit_contrast : float
        Bits whose ``|pattern - inverse|`` is below this are weak; a pixel with
        two weak bits is invalid (one is allowed, next to a stripe boundary).
    min_bit_contrast_fraction : float
        ... or below this fraction of the pixel's modulation.
    saturation_level : float or None
        Pixels whose white frame reaches this are invalid (clipped readings
        misplace stripe edges; a specular highlight's blur spills light that
        does not belong to the pixel). None keeps them. Not applied to float32
        frames (merged exposures carry their own saturation mask).
    min_neighbour_modulation_fraction : float or None
        Pixels whose modulation is below this fraction of the largest in their
        3x3 neighbourhood are invalid: mixed pixels on shadow and depth edges
        (:func:`scanner.decoding.robust.mixed_pixel_mask`). None keeps them.
    min_resolved_fraction : float or None
        The finest bits that fewer than this share of the lit pixels resolve (their
        contrast above the bit threshold) are left out of the code, image-wide: their
        stripes are finer than the camera's blur or its pixels (a soft lens, a small
        sensor), and requiring them would invalidate every pixel rather than cost a
        little precision, which the sub-pixel stripe edges of the coarser bits win back
        (:func:`scanner.decoding.stripe_subpixel.refine_stripes` with the decoding's
        ``column_step``). None keeps every bit (codes that need each of them: XOR codes,
        phase unwrapping).
    """

    min_modulation: float = 12.0
    min_bit_contrast: float = 3.0
    min_bit_contrast_fraction: float = 0.08
    saturation_level: float | None = None
    min_neighbour_modulation_fraction: float | None = None
    min_resolved_fraction: float | None = 0.5


def _resolved_bits(stack: np.ndarray, white_i: int, black_i: int, pairs: np.ndarray,
                   options: GrayDecodeOptions, scale: float) -> int:
    """How many of ``pairs`` (frame indices, most significant first) to decode: the finest
    unresolved ones left out. Judged on every 4th row and column of the lit pixels, with the
    decoder's own bit threshold."""
    if options.min_resolved_fraction is None or len(pairs) < 3:
        return len(pairs)
    sub = (slice(None, None, 4), slice(None, None, 4))
    modulation = stack[white_i][sub].astype(np.float32) - stack[black_i][sub]
    lit = modulation >= options.min_modulation * scale
    if lit.sum() < 100:
        return len(pairs)
    thr = np.maximum(modulation * options.min_bit_contrast_fraction,
                     math.ceil(options.min_bit_contrast * scale))[lit]
    keep = len(pairs)
    while keep > 2:       # at least the two coarsest bits
        pos, neg = pairs[keep - 1]
        contrast = np.abs(stack[pos][sub].astype(np.float32) - stack[neg][sub])[lit]
        if float(np.mean(contrast >= thr)) >= options.min_resolved_fraction:
            break
        keep -= 1
    return keep


def _threshold_scale(white: np.ndarray, dtype) -> float:
    """Factor from 8-bit grey levels to the frames' levels (uint16: by the white frame's bit depth)."""
    if dtype != np.uint16:
        return 1.0
    top = float(np.percentile(np.asarray(white)[::4, ::4], 99.9))
    bits = next((b for b in (10, 12, 14) if top < (1 << b)), 16)
    return ((1 << bits) - 1) / 255.0


def decode_gray_code(frames: np.ndarray | list[np.ndarray], sequence: GrayCodeSequence, *,
                     options: GrayDecodeOptions = GrayDecodeOptions(),
                     frame_indices: list[int] | None = None) -> GrayCodeDecoding:
    """Decode camera frames of a Gray-code sequence into projector coordinates.

    Parameters
    ----------
    frames : (N, H, W) array or list of (H, W) arrays
        Grey uint8 or uint16 camera images, one per pattern of ``sequence``, in
        its order; or float32 images in grey levels of 8-bit images (e.g. merged
        exposures, :func:`scanner.decoding.robust.merge_exposures`).
    sequence : GrayCodeSequence
    options : GrayDecodeOptions
    frame_indices : list of int, optional
        Pattern ``i`` of ``sequence`` is ``frames[frame_indices[i]]`` (e.g. the
        Gray-code frames inside a longer capture, without copying them out).

    Returns
    -------
    GrayCodeDecoding

    Raises
    ------
    ScannerError
        If the number, shape or type of the frames does not fit the sequence.
    """
    if frame_indices is None:
        frame_indices = list(range(len(frames)))
    if len(frame_indices) != len(sequence):
        raise ScannerError(f"Gray-code decoding needs {len(sequence)} frames for this projector, "
                           f"got {len(frame_indices)}; capture the whole sequence")
    first = np.asarray(frames[frame_indices[0]])
    if first.ndim != 2 or first.dtype not in (np.uint8, np.uint16, np.float32):
        raise ScannerError(f"Gray-code frames must be grey uint8, uint16 or float32 images, got {first.dtype} "
                           f"of shape {first.shape}; convert colour frames to grey first")
    shape, dtype = first.shape, first.dtype
    if isinstance(frames, np.ndarray) and frames.ndim == 3:
        stack = frames                      # the usual case: no copy
    else:
        for i in frame_indices:
            if frames[i].shape != shape or frames[i].dtype != dtype:
                raise ScannerError("Gray-code frames differ in size or type; all must come from one camera")
        stack = np.stack([np.asarray(frames[i]) for i in frame_indices])
        frame_indices = list(range(len(frame_indices)))
    if stack.dtype != dtype:
        raise ScannerError("Gray-code frames differ in size or type; all must come from one camera")
    index = {s.name: frame_indices[i] for i, s in enumerate(sequence.specs)}
    scale = _threshold_scale(stack[index["white"]], dtype)
    axes = []
    for axis, n in (("col", sequence.width), ("row", sequence.height)):
        bits = sorted((s for s in sequence.specs if s.axis == axis and not s.inverted), key=lambda s: -s.bit)
        axes.append((axis, n, np.array([(index[s.name], index[s.name + "_inv"]) for s in bits],
                                       np.int64).reshape(-1, 2)))
    h = shape[0]
    white, black = index["white"], index["black"]
    steps = {}
    if sequence.xor_base_bit is None:
        for i, (axis, n, pairs) in enumerate(axes):
            keep = _resolved_bits(stack, white, black, pairs, options, scale)
            if keep < len(pairs):
                steps[axis] = 1 << (len(pairs) - keep)
                axes[i] = (axis, n, pairs[:keep])
                log.info("Gray-code %s: the %d finest bit(s) are below the camera's resolution; stripes of %d",
                         axis, len(pairs) - keep, steps[axis])
    axes = [(axis, n, pairs, steps.get(axis, 1)) for axis, n, pairs in axes]
    res = GrayCodeDecoding(
        column=np.empty(shape, np.int16), row=np.full(shape, -1, np.int16),
        column_valid=np.empty(shape, bool), row_valid=np.zeros(shape, bool), lit=np.empty(shape, bool),
        modulation=np.empty(shape, dtype), column_contrast=np.empty(shape, dtype),
        row_contrast=np.zeros(shape, dtype), column_step=steps.get("col", 1), row_step=steps.get("row", 1))
    xor = -1 if sequence.xor_base_bit is None else int(sequence.xor_base_bit)
    luts = _lookup_tables(dtype, options, scale) if dtype.kind == "u" else None

    def strip(r0: int) -> None:
        rows = slice(r0, min(r0 + _STRIP_ROWS, h))
        _decode_rows(stack, white, black, axes, options, scale, res, rows, xor, luts)

    starts = range(0, h, _STRIP_ROWS)
    if len(starts) > 1 and kernel_threads() > 1:
        with ThreadPoolExecutor(kernel_threads()) as pool:
            list(pool.map(strip, starts))
    else:
        for r0 in starts:
            strip(r0)
    if options.min_neighbour_modulation_fraction is not None:
        mixed = ~mixed_pixel_mask(stack[white], stack[black], fraction=options.min_neighbour_modulation_fraction)
        for coord, valid in ((res.column, res.column_valid), (res.row, res.row_valid)):
            valid[mixed] = False
            coord[mixed] = -1
    return res


# Strips of rows keep every intermediate image in the CPU cache; the OpenCV calls and the
# compiled kernel release the GIL, so strips run in parallel threads.
_STRIP_ROWS = 128
# A pixel whose darker reading of some bit's pattern/inverse pair lies more than this
# fraction of the modulation above black gets light that does not follow the pattern.
_OFF_TOLERANCE = 0.85


def _thresholds(white: np.ndarray, black: np.ndarray, options: GrayDecodeOptions, scale: float,
                modulation: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """``white - black`` (saturating), the lit mask (0/255), the bit threshold and the largest
    plausible "off" reading, with OpenCV's arithmetic."""
    dtype = white.dtype
    modulation = cv2.subtract(white, black, dst=modulation)  # saturating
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
    return modulation, lit, thr, off_max


def _lookup_tables(dtype: np.dtype, options: GrayDecodeOptions, scale: float) -> tuple[np.ndarray, ...]:
    """For integer frames: :func:`_thresholds` as tables by modulation (lit, threshold, the "off"
    margin) and by white (not saturated), filled by OpenCV itself on every possible value."""
    levels = np.arange(np.iinfo(dtype).max + 1, dtype=dtype).reshape(1, -1)
    zero = np.zeros_like(levels)
    _, lit, thr, off = _thresholds(levels, zero, dataclasses.replace(options, saturation_level=None), scale)
    sat = np.full(levels.shape, 255, np.uint8)
    if options.saturation_level is not None:
        sat = cv2.compare(levels, options.saturation_level * scale, cv2.CMP_LT)
    return lit.ravel(), sat.ravel(), thr.ravel(), off.ravel()


def _decode_rows(frames: np.ndarray, white_i: int, black_i: int, axes, options: GrayDecodeOptions,
                 scale: float, res: GrayCodeDecoding, rows: slice, xor_base_bit: int, luts) -> None:
    """Decode one strip of rows into ``res`` (see :func:`decode_gray_code`)."""
    white, black = frames[white_i, rows], frames[black_i, rows]
    dtype = white.dtype
    if luts is None:                    # float32 frames
        _, lit, thr, off_max = _thresholds(white, black, options, scale, res.modulation[rows])
    else:                               # integer frames: one pass through OpenCV-made tables
        lit = np.empty(white.shape, np.uint8)
        thr, off_max = np.empty_like(white), np.empty_like(white)
        prepare_rows(white, black, *luts, res.modulation[rows], lit, thr, off_max)
    top = np.iinfo(dtype).max if dtype.kind == "u" else np.finfo(dtype).max
    lit_out = res.lit[rows]
    for axis, n, pairs, step in axes:
        if not len(pairs):
            continue
        # One weak bit is allowed: next to a stripe boundary exactly one Gray bit is ambiguous, and
        # either reading is the right column or its neighbour (the sub-pixel stage then uses that
        # bit's zero crossing). Two weak bits mean the code cannot be trusted.
        if axis == "col":
            out = res.column[rows], res.column_valid[rows], res.column_contrast[rows]
        else:
            out = res.row[rows], res.row_valid[rows], res.row_contrast[rows]
        # With the finest bits left out the kernel decodes stripes ``step`` wide (-(-n // step) of
        # them); each valid pixel's index becomes its stripe's first projector column.
        decode_axis_rows(frames, rows.start, rows.stop, pairs, lit, thr, off_max, -(-n // step), xor_base_bit,
                         dtype.type(top), *out, lit_out)
        if step > 1:
            np.multiply(out[0], np.int16(step), out=out[0], where=out[1])
        lit_out = _NO_LIT
    if lit_out is not _NO_LIT:          # no axis was coded
        np.greater(lit, 0, out=lit_out)


_NO_LIT = np.zeros((0, 0), bool)
