"""Decoding on hard surfaces: merged exposures, and Gray codes without inverse patterns.

Dark surfaces (multi-exposure capture)
    One exposure cannot suit a dark matte patch and a bright highlight at
    once. :func:`merge_exposures` takes the same sequence captured at several
    exposures and, per pixel, keeps the *longest* exposure none of whose frames
    reaches the saturation level, linearised and scaled to the longest
    exposure's units. The camera's response exponent, when not given, is
    estimated from the stacks themselves (:func:`estimate_camera_gamma`: a
    pixel's readings at two exposures differ by the exposure ratio to that
    power). Pixels saturated even at the shortest exposure are
    flagged, so a decoder rejects them rather than decoding clipped readings.
    The choice is made per pixel for the whole sequence (never per frame), so
    each pixel's pattern/inverse comparisons and phase use readings of one
    exposure: an inexact camera response only shifts the absolute thresholds,
    not the decoded code. The merged frames are float32 and both decoders
    (:func:`scanner.decoding.graycode.decode_gray_code`,
    :func:`scanner.decoding.phase_decode.decode_phase_shift`) take them as they are.

Per-pixel thresholds
    With inverse patterns the Gray decoder compares each pattern with its
    inverse (the most robust threshold). Captures without inverses, such as
    many public data sets, are decoded by :func:`decode_gray_bits` against a
    per-pixel threshold: the mean of captured white and black frames when
    there are some, else the midpoint of the pixel's own brightest and darkest
    reading over the bit patterns (each Gray bit but the most significant is
    on for half the stripes, so a pixel sees both states unless it lies in the
    wide stripes of every bit).

Mixed pixels
    A camera pixel on a cast-shadow boundary or a depth edge sees light from
    two surface points with unrelated projector coordinates, and decodes to
    the brighter one's, not to the point at its centre: on the simulated rig at
    256 pixels these are 0.8 % of the decoded pixels and almost all of the
    decodes wrong by more than a projector pixel. Such a pixel is only partly
    lit, so its white-black modulation is well below its brightest neighbour's:
    :func:`mixed_pixel_mask` keeps pixels with at least a fraction of the
    largest modulation in their 3x3 neighbourhood (0.5 removes 95 % of the
    wrong decodes for 3 % of the pixels). The price is a one-pixel line along
    albedo edges of more than that contrast.

Ambient light needs nothing more: pattern/inverse and white/black
differences cancel it, and the modulation thresholds are relative to the
pixel's white-black range. Saturation is rejected by the decoders' own
``saturation_level`` options; global illumination by the XOR codes of
:mod:`scanner.decoding.graycode`.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from calibration.errors import ScannerError


def mixed_pixel_mask(white: np.ndarray, black: np.ndarray, *, fraction: float) -> np.ndarray:
    """Pixels whose modulation is at least ``fraction`` of the largest in their 3x3 neighbourhood.

    Parameters
    ----------
    white, black : (H, W) arrays
        The full-on and full-off frames (any one type).
    fraction : float
        In [0, 1].

    Returns
    -------
    (H, W) bool
        True where the pixel is not a mixed pixel (see the module docstring).
    """
    modulation = cv2.subtract(np.asarray(white), np.asarray(black))
    if modulation.dtype.kind == "f":
        np.maximum(modulation, 0, out=modulation)
    brightest = cv2.dilate(modulation, np.ones((3, 3), np.uint8))
    return modulation.astype(np.float32) >= np.float32(fraction) * brightest.astype(np.float32)


@dataclass(eq=False)
class MergedFrames:
    """A sequence merged from several exposures.

    Attributes
    ----------
    frames : (N, H, W) float32
        Linear readings in grey levels of 8-bit images at the longest exposure
        (values of pixels taken from shorter exposures can exceed 255).
    exposure_index : (H, W) int8
        Index into ``exposures_s`` of the exposure each pixel was taken from.
    saturated : (H, W) bool
        Saturated even at the shortest exposure: decode nothing there.
    exposures_s : tuple of float
    camera_gamma : float
        The response exponent used (given or estimated).
    """

    frames: np.ndarray
    exposure_index: np.ndarray
    saturated: np.ndarray
    exposures_s: tuple[float, ...]
    camera_gamma: float = 1.0


def estimate_camera_gamma(stacks: Sequence[np.ndarray], exposures_s: Sequence[float], *,
                          low: float = 20.0, high: float = 235.0) -> float:
    """The camera's encoding exponent (``value ~ linear ** gamma``) from one scene at several exposures.

    For each pair of consecutive exposures, the median over pixels read
    between ``low`` and ``high`` (8-bit grey levels) at both of
    ``log(v_long / v_short) / log(e_long / e_short)``; the median over pairs.
    Returns 1.0 (linear) when no pixel qualifies. (The calibration's
    :func:`calibration.projector_response.fit_camera_gamma` needs three exposures
    of one still scene; this works from two, using every frame of the sequence.)
    """
    order = sorted(range(len(stacks)), key=lambda i: exposures_s[i])
    estimates = []
    for a, b in itertools.pairwise(order):
        if exposures_s[b] <= exposures_s[a]:
            continue
        unit = float(np.iinfo(stacks[a].dtype).max) / 255.0
        va = np.asarray(stacks[a], np.float32).ravel() / unit
        vb = np.asarray(stacks[b], np.float32).ravel() / unit
        ok = (va >= low) & (va <= high) & (vb >= low) & (vb <= high)
        if ok.sum() >= 100:
            estimates.append(float(np.median(np.log(vb[ok] / va[ok]))) / np.log(exposures_s[b] / exposures_s[a]))
    return float(np.median(estimates)) if estimates else 1.0


def merge_exposures(stacks: Sequence[np.ndarray], exposures_s: Sequence[float], *,
                    camera_gamma: float | None = None, saturation_level: float = 250.0) -> MergedFrames:
    """Merge one sequence captured at several exposures, per pixel (see the module docstring).

    Parameters
    ----------
    stacks : sequence of (N, H, W) uint8 or uint16 arrays
        The sequence's frames at each exposure, in the same pattern order.
    exposures_s : sequence of float
        Exposure of each stack.
    camera_gamma : float or None
        The camera's encoding ``value = linear ** camera_gamma``; None: estimated
        from the stacks (:func:`estimate_camera_gamma`).
    saturation_level : float
        Readings at or above this (grey levels of 8-bit images) are saturated.

    Returns
    -------
    MergedFrames
    """
    if len(stacks) != len(exposures_s) or not stacks:
        raise ScannerError(f"merging exposures needs one frame stack per exposure, got {len(stacks)} stacks "
                           f"for {len(exposures_s)} exposures")
    stacks = [np.asarray(s) for s in stacks]
    shape, dtype = stacks[0].shape, stacks[0].dtype
    if len(shape) != 3 or dtype not in (np.uint8, np.uint16):
        raise ScannerError(f"exposure stacks must be (N, H, W) uint8 or uint16 arrays, got {dtype} {shape}")
    if any(s.shape != shape or s.dtype != dtype for s in stacks):
        raise ScannerError("exposure stacks differ in size, type or frame count; capture the same sequence "
                           "at every exposure")
    if any(not e > 0 for e in exposures_s):
        raise ScannerError(f"exposures must be positive, got {list(exposures_s)}")
    if camera_gamma is None:
        camera_gamma = estimate_camera_gamma(stacks, exposures_s) if len(stacks) > 1 else 1.0
    top = float(np.iinfo(dtype).max)
    unit = top / 255.0
    levels = np.arange(int(top) + 1, dtype=np.float64)
    linear = top * (levels / top) ** (1.0 / camera_gamma)
    lut = (linear / unit).astype(np.float32)
    longest = max(exposures_s)
    order = sorted(range(len(stacks)), key=lambda i: exposures_s[i])      # shortest first
    h, w = shape[1:]
    chosen = np.full((h, w), order[0], np.int8)
    saturated = np.zeros((h, w), bool)
    for rank, i in enumerate(order):
        peak = np.max(stacks[i], axis=0)
        ok = peak < saturation_level * unit
        if rank == 0:
            saturated = ~ok
        chosen[ok] = i           # later (longer) unsaturated exposures override shorter ones
    out = np.empty(shape, np.float32)
    for i in order:
        sel = chosen == i
        if not sel.any():
            continue
        factor = np.float32(longest / exposures_s[i])
        for k in range(shape[0]):
            f = stacks[i][k]
            v = cv2.LUT(f, lut) if dtype == np.uint8 else lut[f]
            np.multiply(v, factor, out=out[k], where=sel)
    return MergedFrames(out, chosen, saturated, tuple(float(e) for e in exposures_s), float(camera_gamma))


@dataclass(eq=False)
class BitDecoding:
    """Result of :func:`decode_gray_bits`.

    Attributes
    ----------
    code : (H, W) int32
        Decoded (binary) stripe index; -1 where invalid.
    valid : (H, W) bool
    threshold : (H, W) float32
        The per-pixel threshold used.
    modulation : (H, W) float32
        The range the threshold splits (white - black, or brightest - darkest reading).
    """

    code: np.ndarray
    valid: np.ndarray
    threshold: np.ndarray
    modulation: np.ndarray


def decode_gray_bits(bit_frames: np.ndarray | Sequence[np.ndarray], *, white: np.ndarray | None = None,
                     black: np.ndarray | None = None, min_modulation: float = 12.0,
                     min_bit_contrast_fraction: float = 0.08) -> BitDecoding:
    """Decode Gray-code frames captured without inverse patterns, with per-pixel thresholds.

    Parameters
    ----------
    bit_frames : (B, H, W) array or sequence of (H, W) arrays
        One frame per Gray bit, most significant first.
    white, black : (H, W) arrays, optional
        Captured full-on and full-off frames; both or neither.
    min_modulation : float
        Pixels whose range (see :class:`BitDecoding`) is below this are invalid.
    min_bit_contrast_fraction : float
        A bit whose reading lies within this fraction of the range of the
        threshold is weak; two weak bits make the pixel invalid (one is allowed,
        next to a stripe edge).

    Returns
    -------
    BitDecoding
    """
    stack = np.asarray(bit_frames, dtype=np.float32)
    if stack.ndim != 3 or len(stack) == 0:
        raise ScannerError(f"Gray-code bits must be a stack of grey frames, got shape {stack.shape}")
    if (white is None) != (black is None):
        raise ScannerError("give both the white and the black frame, or neither")
    if white is not None:
        hi, lo = np.asarray(white, np.float32), np.asarray(black, np.float32)
    else:
        hi, lo = stack.max(axis=0), stack.min(axis=0)
    threshold = (hi + lo) * np.float32(0.5)
    modulation = hi - lo
    weak_limit = modulation * np.float32(min_bit_contrast_fraction / 2)
    code = np.zeros(threshold.shape, np.int32)
    weak = np.zeros(threshold.shape, np.int8)
    for frame in stack:
        d = frame - threshold
        code = (code << 1) | (d > 0)
        weak += np.abs(d) < weak_limit
    shift = 1
    while shift < len(stack):
        code ^= code >> shift
        shift *= 2
    valid = (modulation >= min_modulation) & (weak <= 1)
    code[~valid] = -1
    return BitDecoding(code, valid, threshold, modulation)
