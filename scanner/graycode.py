"""Binary-reflected Gray-code structured light: patterns and a vectorised decoder.

The sequence is a white and a black frame, then for the projector's columns
(and rows) one pattern per bit, most significant first, each followed by its
inverse. A camera pixel's bit is read by comparing the pattern with its inverse,
which cancels albedo, ambient light and the projector's response without any
global threshold.

The decoder is written here rather than taken from OpenCV contrib
(``cv2.structured_light.GrayCodePattern``) because that one is about 40x slower
on a 1280x1024 camera (it loops over pixels in C++ with per-pixel vectors) and
returns no per-pixel quality. This one works a bit plane at a time on whole
images: a comparison, an absolute difference and a running minimum per bit, and
the Gray-to-binary conversion carried along bit by bit (see
``benchmarks/gray_decode.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from calibration.errors import ScannerError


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
    """

    width: int
    height: int
    specs: list[PatternSpec]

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
        line = ((code >> s.bit) & 1).astype(bool) ^ s.inverted
        line = np.where(line, 255, 0).astype(np.uint8)
        if s.axis == "col":
            return np.broadcast_to(line[None, :], (self.height, self.width)).copy()
        return np.broadcast_to(line[:, None], (self.height, self.width)).copy()

    def images(self) -> list[np.ndarray]:
        return [self.image(i) for i in range(len(self))]


def bits_for(n: int) -> int:
    """Number of bits needed to code ``n`` stripes."""
    return max(1, math.ceil(math.log2(n)))


def gray_code_sequence(width: int, height: int, *, rows: bool = True) -> GrayCodeSequence:
    """The Gray-code sequence for a ``width`` x ``height`` projector.

    Parameters
    ----------
    width, height : int
        Projector resolution in pixels.
    rows : bool
        Also code the projector rows (needed to triangulate with lens
        distortion and for least-squares intersection).
    """
    if width < 2 or height < 2:
        raise ValueError(f"projector resolution must be at least 2x2, got {width}x{height}")
    specs = [PatternSpec("white", None, -1, False), PatternSpec("black", None, -1, False)]
    axes = [("col", width)] + ([("row", height)] if rows else [])
    for axis, n in axes:
        for bit in reversed(range(bits_for(n))):
            specs.append(PatternSpec(f"{axis}_bit{bit}", axis, bit, False))
            specs.append(PatternSpec(f"{axis}_bit{bit}_inv", axis, bit, True))
    return GrayCodeSequence(width, height, specs)


@dataclass(eq=False)
class GrayCodeDecoding:
    """Per-pixel result of decoding a Gray-code capture.

    Attributes
    ----------
    column, row : (H, W) int32
        Decoded projector column / row index; -1 where invalid.
    column_valid, row_valid : (H, W) bool
    lit : (H, W) bool
        The projector's white frame is clearly brighter than its black frame
        (not in shadow, not background).
    modulation : (H, W) float32
        ``white - black`` in grey levels.
    column_margin, row_margin : (H, W) float32
        The weakest bit's ``|pattern - inverse|`` divided by the modulation,
        in [0, 1]: a per-pixel decoding confidence.
    """

    column: np.ndarray
    row: np.ndarray
    column_valid: np.ndarray
    row_valid: np.ndarray
    lit: np.ndarray
    modulation: np.ndarray
    column_margin: np.ndarray
    row_margin: np.ndarray


@dataclass(frozen=True)
class GrayDecodeOptions:
    """Thresholds of the decoder, in grey levels of 8-bit images (scaled for 16-bit).

    Attributes
    ----------
    min_modulation : float
        ``white - black`` below this marks a pixel unlit (shadow, background).
    min_bit_contrast : float
        A bit whose ``|pattern - inverse|`` is below this makes the pixel invalid.
    min_bit_contrast_fraction : float
        ... or below this fraction of the pixel's modulation.
    """

    min_modulation: float = 12.0
    min_bit_contrast: float = 3.0
    min_bit_contrast_fraction: float = 0.08


def decode_gray_code(frames: np.ndarray | list[np.ndarray], sequence: GrayCodeSequence, *,
                     options: GrayDecodeOptions = GrayDecodeOptions()) -> GrayCodeDecoding:
    """Decode camera frames of a Gray-code sequence into projector coordinates.

    Parameters
    ----------
    frames : (N, H, W) array or list of (H, W) arrays
        Grey uint8 or uint16 camera images, one per pattern of ``sequence``, in
        its order.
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
    if first.ndim != 2 or first.dtype not in (np.uint8, np.uint16):
        raise ScannerError(f"Gray-code frames must be grey uint8 or uint16 images, got {first.dtype} "
                           f"of shape {first.shape}; convert colour frames to grey first")
    shape, dtype = first.shape, first.dtype
    for f in frames:
        if f.shape != shape or f.dtype != dtype:
            raise ScannerError("Gray-code frames differ in size or type; all must come from one camera")
    scale = 1.0 if dtype == np.uint8 else 257.0
    by_name = {s.name: i for i, s in enumerate(sequence.specs)}
    white = np.asarray(frames[by_name["white"]])
    black = np.asarray(frames[by_name["black"]])
    modulation = cv2.subtract(white, black)  # saturating
    lit = cv2.compare(modulation, options.min_modulation * scale, cv2.CMP_GE)  # 0/255 masks below
    mid = cv2.addWeighted(white, 0.5, black, 0.5, 0.0)
    # Per-pixel bit threshold: max(absolute, fraction of modulation).
    thr = cv2.max(cv2.multiply(modulation, options.min_bit_contrast_fraction),
                  np.full(shape, math.ceil(options.min_bit_contrast * scale), dtype))
    modulation_f = modulation.astype(np.float32)

    out = {}
    for axis, n in (("col", sequence.width), ("row", sequence.height)):
        bits = sorted((s for s in sequence.specs if s.axis == axis and not s.inverted),
                      key=lambda s: -s.bit)
        if not bits:
            out[axis] = (np.full(shape, -1, np.int32), np.zeros(shape, bool), np.zeros(shape, np.float32))
            continue
        value = np.zeros(shape, np.uint16 if len(bits) <= 16 else np.uint32)
        binary = np.zeros(shape, np.uint8)      # current binary bit, 0/255
        weakest = np.full(shape, np.iinfo(dtype).max, dtype)
        consistent = lit.copy()
        for s in bits:
            pos = np.asarray(frames[by_name[s.name]])
            neg = np.asarray(frames[by_name[s.name + "_inv"]])
            # Gray to binary on the fly: b_k = b_(k+1) xor g_k, most significant bit first.
            cv2.bitwise_xor(binary, cv2.compare(pos, neg, cv2.CMP_GT), dst=binary)
            np.add(value, value, out=value)
            np.add(value, binary & 1, out=value, casting="unsafe")
            cv2.min(weakest, cv2.absdiff(pos, neg), dst=weakest)
            # A pattern and its inverse must lie on either side of the pixel's mid level.
            cv2.min(consistent, cv2.bitwise_xor(cv2.compare(pos, mid, cv2.CMP_GT),
                                                cv2.compare(neg, mid, cv2.CMP_GT)), dst=consistent)
        cv2.min(consistent, cv2.compare(weakest, thr, cv2.CMP_GE), dst=consistent)
        if n < (1 << len(bits)):
            cv2.min(consistent, cv2.compare(value, n, cv2.CMP_LT), dst=consistent)
        valid = consistent > 0
        margin = cv2.min(cv2.divide(weakest.astype(np.float32), modulation_f), 1.0)
        coord = value.astype(np.int32)
        coord[~valid] = -1
        out[axis] = (coord, valid, margin)

    (col, col_valid, col_margin), (row, row_valid, row_margin) = out["col"], out["row"]
    return GrayCodeDecoding(col, row, col_valid, row_valid, lit > 0, modulation_f, col_margin, row_margin)
