"""Decoding phase-shift captures into continuous projector coordinates.

For each axis and period the N readings ``I_n = A + B cos(phi - 2 pi n / N)``
give ``phi = atan2(sum I_n sin d_n, sum I_n cos d_n)`` and the modulation
``B = 2 / N |sum I_n exp(i d_n)|`` (the least-squares sinusoid). The sums are
taken in float32 on strips of rows that stay in the CPU cache, in two threads
(OpenCV's arithmetic releases the GIL), with the frames converted (and, if a
camera response is given, linearised) by one lookup table. (A (2, N) x (N,
pixels) matrix product per strip measured slower under load: it needs the
strip's frames stacked and converted first.) The Gray-code part
of complementary Gray unwrapping is decoded by :func:`scanner.decoding.graycode.decode_gray_code`.
The unwrapping schemes are described in :mod:`scanner.decoding.phase_shift`.

This is written here rather than taken from OpenCV contrib's
``cv2.structured_light.SinusoidalPattern``: that one has no Gray-code or
multi-frequency unwrapping (it unwraps spatially, per connected region, up to
an unknown offset of whole periods), no per-pixel modulation or saturation
mask, and lives in the contrib build, which cannot share an environment with
the project's OpenCV (``benchmarks/decoders.py`` compares the two).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from calibration.errors import ScannerError
from scanner.decoding.graycode import GrayDecodeOptions, decode_gray_code
from scanner.decoding.phase_shift import PhaseShiftSequence
from scanner.decoding.robust import mixed_pixel_mask

_STRIP_ROWS = 128
_WORKERS = min(2, os.cpu_count() or 1)


@dataclass(frozen=True)
class PhaseDecodeOptions:
    """Thresholds of the phase decoder, in grey levels of 8-bit images (scaled for 16-bit).

    Attributes
    ----------
    min_modulation : float
        Pixels whose finest-period modulation ``B`` is below this are invalid.
    min_modulation_fraction : float
        ... or below this fraction of ``(white - black) / 2`` (the modulation a
        perfectly sharp, linear view would have): defocus, subsurface
        scattering and interreflections lower it.
    saturation_level : float or None
        Pixels whose white frame reaches this are rejected (a clipped sinusoid
        decodes to a wrong phase); None keeps them.
    camera_gamma : float or None
        The camera's encoding ``value = linear ** camera_gamma`` (e.g. 1 / 2.2);
        readings are linearised before decoding. None: taken as linear.
    noise_grey : float
        Reading noise (grey levels) assumed for the ``*_sigma_px`` estimates.
    min_neighbour_modulation_fraction : float or None
        Pixels whose white-black modulation is below this fraction of the
        largest in their 3x3 neighbourhood are invalid: mixed pixels on shadow
        and depth edges (:func:`scanner.decoding.robust.mixed_pixel_mask`).
        None keeps them.
    max_level_disagreement : float
        Temporal unwrapping: pixels where a coarser level's coordinate differs
        from the unwrapped finer one by more than this fraction of the finer
        period are invalid.
    gray : GrayDecodeOptions
        For the Gray code of complementary Gray unwrapping (and the lit mask).
    """

    min_modulation: float = 2.0
    min_modulation_fraction: float = 0.15
    saturation_level: float | None = 254.0
    camera_gamma: float | None = None
    noise_grey: float = 1.5
    min_neighbour_modulation_fraction: float | None = None
    max_level_disagreement: float = 0.25
    gray: GrayDecodeOptions = field(default_factory=GrayDecodeOptions)


@dataclass(eq=False)
class PhaseDecoding:
    """Per-pixel result of decoding a phase-shift capture.

    Attributes
    ----------
    column, row : (H, W) float32
        Continuous projector column / row (pixel centres at integers); NaN where
        invalid (``row`` all NaN when rows were not coded).
    column_valid, row_valid : (H, W) bool
    column_phase, row_phase : (H, W) float32
        Wrapped phase of the finest period, [0, 2 pi).
    column_modulation, row_modulation : (H, W) float32
        ``B`` of the finest period, grey levels (linearised if a camera gamma was given).
    column_sigma_px, row_sigma_px : (H, W) float32
        Expected coordinate error from the modulation: ``T / (2 pi) * noise / (B sqrt(N / 2))``.
    column_confidence, row_confidence : (H, W) float32
        ``B`` over ``(white - black) / 2``, clipped to [0, 1]: a per-pixel decoding confidence.
    lit : (H, W) bool
        White clearly brighter than black.
    saturated : (H, W) bool
        The white frame reached ``saturation_level``.
    """

    column: np.ndarray
    row: np.ndarray
    column_valid: np.ndarray
    row_valid: np.ndarray
    column_phase: np.ndarray
    row_phase: np.ndarray
    column_modulation: np.ndarray
    row_modulation: np.ndarray
    column_sigma_px: np.ndarray
    row_sigma_px: np.ndarray
    column_confidence: np.ndarray
    row_confidence: np.ndarray
    lit: np.ndarray
    saturated: np.ndarray


def _lookup_table(dtype: np.dtype, camera_gamma: float | None) -> np.ndarray | None:
    if dtype.kind == "f":
        return None
    top = float(np.iinfo(dtype).max)
    v = np.arange(int(top) + 1, dtype=np.float64)
    lin = v if camera_gamma is None else top * (v / top) ** (1.0 / camera_gamma)
    return lin.astype(np.float32)


def _to_float(frame: np.ndarray, lut: np.ndarray | None) -> np.ndarray:
    if lut is None:
        return frame
    if frame.dtype == np.uint8:
        return cv2.LUT(frame, lut)
    return lut[frame]


def _wrapped_phase(frames: list[np.ndarray], lut: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Wrapped phase [0, 2 pi) and modulation B of N equally shifted readings (float32)."""
    n = len(frames)
    c = np.zeros(frames[0].shape, np.float32)
    s = np.zeros(frames[0].shape, np.float32)
    for k, f in enumerate(frames):
        v = _to_float(f, lut)
        d = 2 * math.pi * k / n
        cv2.scaleAdd(v, math.cos(d), c, dst=c)
        cv2.scaleAdd(v, math.sin(d), s, dst=s)
    phase = cv2.phase(c, s)
    mod = cv2.magnitude(c, s)
    mod *= np.float32(2.0 / n)
    return phase, mod


def wrapped_phase(frames: np.ndarray | list[np.ndarray], *, camera_gamma: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Wrapped phase and modulation of N equally shifted sinusoid readings (shift ``2 pi n / N``).

    For captures not made from a :class:`PhaseShiftSequence` (e.g. public
    three-step data sets).

    Parameters
    ----------
    frames : (N, H, W) array or list of (H, W) arrays, N >= 3
        uint8, uint16 or float32 grey frames, in shift order.
    camera_gamma : float or None
        See :class:`PhaseDecodeOptions`.

    Returns
    -------
    phase : (H, W) float32
        In [0, 2 pi).
    modulation : (H, W) float32
        ``B`` in grey levels.
    """
    frames = [np.asarray(f) for f in frames]
    if len(frames) < 3:
        raise ScannerError(f"phase shifting needs at least 3 frames, got {len(frames)}")
    return _wrapped_phase(frames, _lookup_table(frames[0].dtype, camera_gamma))


def decode_phase_shift(frames: np.ndarray | list[np.ndarray], sequence: PhaseShiftSequence, *,
                       options: PhaseDecodeOptions = PhaseDecodeOptions()) -> PhaseDecoding:
    """Decode camera frames of a phase-shift sequence into continuous projector coordinates.

    Parameters
    ----------
    frames : (N, H, W) array or list of (H, W) arrays
        Grey uint8 or uint16 camera images, one per pattern of ``sequence``, in its order;
        or float32 images already linear, in grey levels of 8-bit images (merged
        exposures, :func:`scanner.decoding.robust.merge_exposures`; their
        saturation is that function's mask, not ``saturation_level``).
    sequence : PhaseShiftSequence
    options : PhaseDecodeOptions

    Returns
    -------
    PhaseDecoding

    Raises
    ------
    ScannerError
        If the number, shape or type of the frames does not fit the sequence.
    """
    if len(frames) != len(sequence):
        raise ScannerError(f"phase-shift decoding needs {len(sequence)} frames for this sequence, "
                           f"got {len(frames)}; capture the whole sequence")
    frames = [np.asarray(f) for f in frames]
    first = frames[0]
    if first.ndim != 2 or first.dtype not in (np.uint8, np.uint16, np.float32):
        raise ScannerError(f"phase-shift frames must be grey uint8, uint16 or float32 images, got {first.dtype} "
                           f"of shape {first.shape}; convert colour frames to grey first")
    if any(f.shape != first.shape or f.dtype != first.dtype for f in frames):
        raise ScannerError("phase-shift frames differ in size or type; all must come from one camera")
    shape, dtype = first.shape, first.dtype
    scale = 257.0 if dtype == np.uint16 else 1.0
    lut = _lookup_table(dtype, options.camera_gamma)
    white, black = frames[sequence.index("white")], frames[sequence.index("black")]
    levels = {axis: [[frames[sequence.index(f"{axis}_p{lv}_s{k}")] for k in range(sequence.steps_of(lv))]
                     for lv in range(len(sequence.periods_px[axis]))] for axis in sequence.axes}
    gray = None
    if sequence.unwrapping == "gray":
        indices = list(sequence.gray_frame_indices())
        # Unwrapping needs every bit of its coarse code (none is left out as unresolved).
        gray_options = replace(options.gray, min_resolved_fraction=None)
        gray = (decode_gray_code(frames, sequence.gray_sequence(), options=gray_options, frame_indices=indices)
                if isinstance(frames, np.ndarray) and frames.ndim == 3 else
                decode_gray_code([frames[i] for i in indices], sequence.gray_sequence(), options=gray_options))
    res = PhaseDecoding(*(np.full(shape, np.nan, np.float32) for _ in range(2)),
                        *(np.zeros(shape, bool) for _ in range(2)),
                        *(np.zeros(shape, np.float32) for _ in range(4)),
                        *(np.full(shape, np.inf, np.float32) for _ in range(2)),
                        *(np.zeros(shape, np.float32) for _ in range(2)),
                        np.zeros(shape, bool), np.zeros(shape, bool))

    def strip(r0: int) -> None:
        rows = slice(r0, min(r0 + _STRIP_ROWS, shape[0]))
        _decode_rows(rows, white, black, levels, gray, sequence, options, lut, scale, res)

    starts = range(0, shape[0], _STRIP_ROWS)
    if len(starts) > 1 and _WORKERS > 1:
        with ThreadPoolExecutor(_WORKERS) as pool:
            list(pool.map(strip, starts))
    else:
        for r0 in starts:
            strip(r0)
    if options.min_neighbour_modulation_fraction is not None:
        mixed = ~mixed_pixel_mask(white, black, fraction=options.min_neighbour_modulation_fraction)
        for coord, valid in ((res.column, res.column_valid), (res.row, res.row_valid)):
            valid[mixed] = False
            coord[mixed] = np.nan
    return res


def _decode_rows(rows: slice, white: np.ndarray, black: np.ndarray, levels: dict, gray, sequence, options,
                 lut: np.ndarray, scale: float, res: PhaseDecoding) -> None:
    """Decode one strip of rows into ``res`` (see :func:`decode_phase_shift`)."""
    w, b = white[rows], black[rows]
    lit = cv2.subtract(w, b) >= options.gray.min_modulation * scale
    saturated = (w >= options.saturation_level * scale if options.saturation_level is not None and lut is not None
                 else np.zeros(w.shape, bool))
    res.lit[rows], res.saturated[rows] = lit, saturated
    base_ok = lit & ~saturated
    half_range = cv2.subtract(_to_float(w, lut), _to_float(b, lut))
    half_range *= np.float32(0.5)
    np.maximum(half_range, np.float32(1e-6), out=half_range)
    for axis, groups in levels.items():
        phases = []
        for i, group in enumerate(groups):
            p, m = _wrapped_phase([f[rows] for f in group], lut)
            phases.append(p)
            if i == 0:
                mod = m
        period = sequence.periods_px[axis][0]
        conf = cv2.divide(mod, half_range)
        np.minimum(conf, np.float32(1.0), out=conf)
        sigma = cv2.divide(np.float32(period / (2 * math.pi) * options.noise_grey * scale
                                      / math.sqrt(sequence.steps / 2)), mod)
        ok = base_ok & (mod >= np.float32(options.min_modulation * scale))
        ok &= conf >= np.float32(options.min_modulation_fraction)
        if gray is not None:
            stripes, stripes_ok = (gray.column, gray.column_valid) if axis == "col" else (gray.row, gray.row_valid)
            u = _unwrap_complementary(phases[0], stripes[rows], period)
            ok &= stripes_ok[rows]
        else:
            u, agree = _unwrap_temporal(phases, sequence.periods_px[axis], options.max_level_disagreement)
            ok &= agree
        x = u
        x -= np.float32(0.5)
        ok &= (x >= np.float32(-0.5)) & (x <= np.float32(sequence.axis_length(axis) - 0.5))
        x[~ok] = np.nan
        if axis == "col":
            res.column[rows], res.column_valid[rows], res.column_phase[rows] = x, ok, phases[0]
            res.column_modulation[rows], res.column_sigma_px[rows], res.column_confidence[rows] = mod, sigma, conf
        else:
            res.row[rows], res.row_valid[rows], res.row_phase[rows] = x, ok, phases[0]
            res.row_modulation[rows], res.row_sigma_px[rows], res.row_confidence[rows] = mod, sigma, conf


def _unwrap_complementary(phase: np.ndarray, stripes: np.ndarray, period: float) -> np.ndarray:
    """``x + 0.5`` from the wrapped phase and the half-period Gray stripe index (see :mod:`scanner.decoding.phase_shift`)."""
    v = stripes.astype(np.int32)
    k1 = v >> 1
    k2 = (v + 1) >> 1
    k = np.where(phase <= np.float32(math.pi / 2), k2, np.where(phase >= np.float32(1.5 * math.pi), k2 - 1, k1))
    u = phase * np.float32(1 / (2 * math.pi))
    u += k.astype(np.float32)
    u *= np.float32(period)
    return u


def _unwrap_temporal(phases: list[np.ndarray], periods: tuple[float, ...],
                     tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Hierarchical unwrapping from the coarsest (absolute) level; also where levels agree."""
    two_pi = np.float32(2 * math.pi)
    coarse = periods[-1]
    u = phases[-1] / two_pi * np.float32(coarse)
    # The coarsest period exceeds the axis by one finest period: values in that gap's upper
    # half are small negative coordinates that wrapped.
    length = coarse - periods[0]
    u = np.where(u > (length + coarse) / 2, u - np.float32(coarse), u).astype(np.float32)
    agree = np.ones(u.shape, bool)
    for phase, period in zip(reversed(phases[:-1]), reversed(periods[:-1])):
        frac = phase / two_pi
        order = np.round(u / np.float32(period) - frac)
        fine = ((frac + order) * np.float32(period)).astype(np.float32)
        agree &= np.abs(fine - u) <= tolerance * period
        u = fine
    return u, agree
