"""The surface's colour at each pixel of a range scan, from the projector's white and black frames.

Under the projector's full white a Lambertian surface point reads, in linear
camera units,

    white = k * rho * cos(theta) / d**2 + ambient,        black = ambient,

with ``rho`` its reflectance per channel, ``theta`` the angle between its normal
and the direction to the projector, ``d`` its distance from the projector and
``k`` one constant of the rig (projector power, exposure, gain). The range scan
gives every pixel's point and normal and the calibration the projector's
position, so the lighting can be divided out:

    rho_hat = (white - black) * (d / d0)**2 / cos(theta),

the reflectance relative to a surface that reads full scale when it faces the
projector at ``d0``, the projector's distance from the turntable axis. This is
``rho`` times the one unknown ``k / d0**2``: colours are right up to a single
brightness (exposure) factor, the same for every view, pixel and channel, so
views blend without seams from shading and only the overall lightness depends
on the exposure.

Frames are linearised with the camera's encoding exponent (``reading = linear
** camera_gamma``), which the calibration session measures from an exposure
bracket (``quality["projector_response"]["camera_gamma"]``); 1/2.2 when it is
not known. Pixels that are clipped in the white frame, lit at grazing
incidence (``cos < min_cos``, where noise is divided by a small number) or
without a valid point get no colour (NaN).
"""

from __future__ import annotations

import numpy as np

from calibration.rig_calibration import RigCalibration
from scanner.geometry.range_scan import RangeScan

#: The camera's encoding exponent when the calibration has not measured it (close to sRGB).
DEFAULT_CAMERA_GAMMA = 1 / 2.2


def camera_gamma_of(calibration: RigCalibration) -> float:
    """The calibration's measured camera encoding exponent, else :data:`DEFAULT_CAMERA_GAMMA`."""
    response = (calibration.quality or {}).get("projector_response") or {}
    gamma = response.get("camera_gamma")
    return float(gamma) if gamma and gamma > 0 else DEFAULT_CAMERA_GAMMA


def _linearised(values: np.ndarray, gamma: float) -> np.ndarray:
    """Camera readings (integer or float in [0, 1]) to linear light in [0, 1], float32 (a lookup for integers)."""
    if np.issubdtype(values.dtype, np.integer):
        full = np.iinfo(values.dtype).max
        lut = (np.arange(full + 1, dtype=np.float64) / full) ** (1.0 / gamma)
        return lut.astype(np.float32)[values]
    return np.clip(values.astype(np.float32), 0.0, 1.0) ** np.float32(1.0 / gamma)


def projector_reference_distance_m(calibration: RigCalibration) -> float:
    """Distance from the projector's centre to the turntable axis (``d0``), metres."""
    centre = calibration.camera_from_projector[:3, 3]
    base = calibration.camera_from_base
    origin, axis = base[:3, 3], base[:3, 2]
    offset = centre - origin
    return float(np.linalg.norm(offset - (offset @ axis) * axis))


def surface_colour(white: np.ndarray, black: np.ndarray, scan: RangeScan, calibration: RigCalibration, *,
                   camera_gamma: float | None = None, min_cos: float = 0.2,
                   clip_fraction: float = 0.98) -> np.ndarray:
    """Relative linear reflectance per pixel, (H, W, 3) float32, NaN where unknown.

    Parameters
    ----------
    white, black : (H, W) or (H, W, 3) arrays
        The frames under the projector's full white and its black (grey frames give grey colour).
    scan : RangeScan
        The view's range scan (camera frame points and normals, pointing towards the camera).
    calibration : RigCalibration
        Gives the projector's position (``camera_from_projector``) and the turntable axis.
    camera_gamma : float, optional
        The camera's encoding exponent; default from the calibration (:func:`camera_gamma_of`).
    min_cos : float
        Pixels lit at a smaller cosine of incidence get no colour.
    clip_fraction : float
        Pixels whose white frame reaches this fraction of full scale in any channel get no colour.
    """
    if calibration.projector is None or calibration.camera_from_projector is None:
        raise ValueError("surface colour needs the projector's pose in the calibration")
    gamma = camera_gamma_of(calibration) if camera_gamma is None else float(camera_gamma)
    h, w = scan.camera.shape
    channels = white.shape[2] if white.ndim == 3 else 1
    white_px, black_px = white.reshape(h * w, channels), black.reshape(h * w, channels)
    # Only the scan's valid pixels are worked on (typically under half of the image).
    full = np.iinfo(white.dtype).max if np.issubdtype(white.dtype, np.integer) else 1.0
    idx = np.flatnonzero(scan.valid.ravel())
    idx = idx[white_px[idx].max(axis=1) < clip_fraction * full]
    signal = np.maximum(_linearised(white_px[idx], gamma) - _linearised(black_px[idx], gamma), 0.0)
    points = scan.points.reshape(-1, 3)[idx]
    normals = scan.normals.reshape(-1, 3)[idx]
    to_light = calibration.camera_from_projector[:3, 3].astype(np.float32) - points
    d2 = np.einsum("nk,nk->n", to_light, to_light)
    cos = np.einsum("nk,nk->n", normals, to_light) / np.sqrt(np.maximum(d2, 1e-18))
    d0 = projector_reference_distance_m(calibration)
    lit = cos >= min_cos
    rho = signal[lit] * (d2[lit] / (d0 * d0 * cos[lit]))[:, None]
    out = np.full((h * w, 3), np.nan, np.float32)
    out[idx[lit]] = rho          # a grey reading fills all three channels
    return out.reshape(h, w, 3)


def with_surface_colour(scan: RangeScan, white: np.ndarray, black: np.ndarray, calibration: RigCalibration,
                        **options) -> RangeScan:
    """``scan`` carrying :func:`surface_colour` (the scan must still be in its camera frame's pixel grid)."""
    return scan.with_colour(surface_colour(white, black, scan, calibration, **options))
