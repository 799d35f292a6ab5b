"""The projector's response (pixel value -> light) measured by the camera, and its inverse.

The camera looks at a matt surface while the projector shows uniform grey levels (including
0 and 255). Per pixel the reading is made linear with the camera's own response, the black
level (what ambient light and the projector's black give) is subtracted and the result divided
by the white level, which cancels albedo, fall-off and vignetting; the median over the well-lit
pixels gives one relative value per grey level. The curve is made monotone
(``np.maximum.accumulate``, projectors do not dim when driven harder), interpolated to 256
entries, and a single ``gamma`` fitted (linear light = (v / 255) ** gamma, least squares in log
space over the levels above the noise floor).

The camera's response matters: most cameras encode their output, so the camera's own gamma
is measured first by :func:`fit_camera_gamma` from an exposure bracket of one scene (light
proportional to exposure time) -- or given when known (1.0 for a camera set to linear output).

For phase shifting: a sinusoid is shown right when pre-distorted by the inverse response,
``compensate(pattern, gamma)`` or ``linearising_lut(response)[pattern]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from calibration.errors import ScannerError


@dataclass(frozen=True, eq=False)
class ProjectorResponse:
    """A measured projector response.

    Attributes
    ----------
    gamma : float
        Fitted exponent: linear light = (value / 255) ** gamma.
    response : (256,) float64
        Measured relative light (0..1, monotone) per pixel value.
    levels : (L,) int
        The grey levels shown.
    measured : (L,) float
        Their relative light (median over pixels, before the monotone fit).
    fit_rms : float
        RMS of ``measured`` about the gamma curve (relative units).
    """

    gamma: float
    response: np.ndarray
    levels: np.ndarray
    measured: np.ndarray
    fit_rms: float

    def quality(self) -> dict:
        return {"gamma": round(self.gamma, 5), "fit_rms": round(self.fit_rms, 5),
                "levels": [int(v) for v in self.levels], "measured": [round(float(v), 5) for v in self.measured]}


def _as_float(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = img.mean(axis=2)
    top = 1.0 if img.dtype.kind == "f" else float(np.iinfo(img.dtype).max)
    return img.astype(np.float64) / top


def fit_camera_gamma(exposures_s: Sequence[float], images: Sequence[np.ndarray], *, dark: np.ndarray | None = None,
                     min_level: float = 0.08, max_level: float = 0.95) -> float:
    """The camera's encoding exponent (reading = linear ** g) from an exposure bracket.

    Parameters
    ----------
    exposures_s : sequence of float
        Exposure times of ``images`` (same scene, same light, same gain).
    images : sequence of (H, W) arrays
    dark : (H, W) array, optional
        A frame with the lens capped or the light off, at the shortest exposure; its reading
        is subtracted in linear units.
    min_level, max_level : float
        Readings (0..1 of full scale) used: above the noise floor, below saturation.

    Raises
    ------
    ScannerError
        Fewer than 3 exposures, or no pixel is usable in 3 of them.
    """
    if len(exposures_s) != len(images) or len(images) < 3:
        raise ScannerError(f"the camera's response needs 3 or more exposures of one scene, got {len(images)}; "
                           f"capture an exposure bracket")
    stack = np.stack([_as_float(i) for i in images])
    t = np.log(np.asarray(exposures_s, float))
    ok = (stack > min_level) & (stack < max_level)
    usable = ok.sum(axis=0) >= 3
    if usable.sum() < 50:
        raise ScannerError("too few pixels are neither dark nor saturated across the exposure bracket; "
                           "light the surface evenly and choose exposures around the normal one")
    # Per pixel: log(reading) = g * log(t) + c_pixel. Pool the slopes over pixels (centred per pixel).
    logs = np.log(np.where(ok, stack, 1.0))
    w = ok & usable[None]
    n = w.sum(axis=0)
    tm = (w * t[:, None, None]).sum(axis=0) / np.maximum(n, 1)
    lm = (w * logs).sum(axis=0) / np.maximum(n, 1)
    dt = np.where(w, t[:, None, None] - tm, 0.0)
    dl = np.where(w, logs - lm, 0.0)
    g = float((dt * dl).sum() / (dt * dt).sum())
    if not 0.1 < g < 3.0:
        raise ScannerError(f"the camera's response exponent came out as {g:.3f}; check that the exposure "
                           f"times are right and the light is steady")
    return g


def fit_projector_response(levels: Sequence[int], images: Sequence[np.ndarray], *, camera_gamma: float = 1.0,
                           mask: np.ndarray | None = None, min_modulation: float = 0.1) -> ProjectorResponse:
    """Fit the projector's response from camera frames of uniform grey levels.

    Parameters
    ----------
    levels : sequence of int
        Projector values shown (0..255); must include 0 and 255.
    images : sequence of (H, W) arrays
        The camera's frames of them.
    camera_gamma : float
        The camera's encoding exponent (reading = linear ** camera_gamma); 1.0 for a linear camera.
    mask : (H, W) bool, optional
        The white surface; default: every pixel whose white-minus-black (linear) is at least
        half of the 95th percentile.
    min_modulation : float
        Pixels with white-minus-black below this (linear, of full scale) are never used.

    Raises
    ------
    ScannerError
        0 or 255 missing, too few levels, or no well-lit pixels.
    """
    levels = np.asarray(levels, dtype=int)
    if len(levels) != len(images):
        raise ScannerError(f"{len(levels)} grey levels but {len(images)} images; give one image per level")
    if 0 not in levels or 255 not in levels or len(np.unique(levels)) < 4:
        raise ScannerError("the projector's response needs frames of levels 0 and 255 and at least 2 in "
                           "between; capture the whole grey ramp")
    lin = np.stack([_as_float(i) for i in images]) ** (1.0 / camera_gamma)
    black = lin[levels == 0].mean(axis=0)
    white = lin[levels == 255].mean(axis=0)
    mod = white - black
    use = mod >= min_modulation
    if mask is None:
        if use.sum() < 50:
            raise ScannerError("too few pixels are lit by the projector; point it at a white surface in view")
        use &= mod >= 0.5 * np.percentile(mod[use], 95)
    else:
        use &= np.asarray(mask, bool)
    if use.sum() < 50:
        raise ScannerError("too few well-lit pixels on the white surface; point the projector at it and "
                           "raise the exposure")
    order = np.argsort(levels, kind="stable")
    uniq = np.unique(levels)
    rel = (lin[:, use] - black[use]) / mod[use]
    measured = np.array([float(np.median(rel[levels == v])) for v in uniq])
    mono = np.clip(np.maximum.accumulate(measured), 0.0, None)
    mono = mono / mono[-1]
    response = np.interp(np.arange(256), uniq, mono)
    x = uniq / 255.0
    sel = (x > 0) & (x < 1) & (measured > 0.01)
    if sel.sum() < 2:
        raise ScannerError("the grey levels give no measurable light between black and white; "
                           "raise the exposure or darken the room")
    gamma = float(np.sum(np.log(x[sel]) * np.log(measured[sel])) / np.sum(np.log(x[sel]) ** 2))
    fit_rms = float(np.sqrt(np.mean((measured - x ** gamma) ** 2)))
    del order
    return ProjectorResponse(gamma=gamma, response=response, levels=uniq, measured=measured, fit_rms=fit_rms)


def linearising_lut(response: np.ndarray | float) -> np.ndarray:
    """(256,) uint8 table: the projector value to send for each wanted linear level ``i / 255``.

    ``response`` is a (256,) measured curve or a gamma; ``lut[pattern]`` pre-distorts an 8-bit
    pattern so the projected light is proportional to it.
    """
    target = np.arange(256) / 255.0
    if np.isscalar(response):
        return np.clip(np.round(255.0 * target ** (1.0 / float(response))), 0, 255).astype(np.uint8)
    r = np.asarray(response, dtype=float).ravel()
    if r.size != 256 or np.any(np.diff(r) < 0):
        raise ScannerError("a projector response must have 256 non-decreasing entries; measure it again")
    r = (r - r[0]) / max(r[-1] - r[0], 1e-12)
    # Invert the monotone curve; flat stretches take their first value.
    uniq_r, first = np.unique(r, return_index=True)
    return np.clip(np.round(np.interp(target, uniq_r, first.astype(float))), 0, 255).astype(np.uint8)


def compensate(image: np.ndarray, gamma: float) -> np.ndarray:
    """Pre-distort a pattern for a projector of response ``gamma``.

    ``image`` is uint8 (values 0..255) or float (linear 0..1); returns uint8 values whose
    projected light is proportional to the input.
    """
    img = np.asarray(image)
    if img.dtype == np.uint8:
        return linearising_lut(float(gamma))[img]
    lin = np.clip(img.astype(np.float64), 0.0, 1.0)
    return np.clip(np.round(255.0 * lin ** (1.0 / float(gamma))), 0, 255).astype(np.uint8)
