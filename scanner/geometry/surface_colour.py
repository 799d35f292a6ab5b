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


def _full_scale(frame: np.ndarray) -> float:
    if np.issubdtype(frame.dtype, np.integer):
        return float(np.iinfo(frame.dtype).max)
    return 1.0


def _rgb(frame: np.ndarray) -> np.ndarray:
    return frame if frame.ndim == 3 else np.repeat(frame[..., None], 3, axis=2)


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
    full = _full_scale(white)
    w = _rgb(white).astype(np.float32) / full
    b = _rgb(black).astype(np.float32) / full
    signal = np.clip(w ** (1.0 / gamma) - b ** (1.0 / gamma), 0.0, None)
    to_light = calibration.camera_from_projector[:3, 3].astype(np.float32) - np.nan_to_num(scan.points)
    d = np.linalg.norm(to_light, axis=2)
    cos = np.einsum("hwk,hwk->hw", scan.normals, to_light) / np.maximum(d, 1e-9)
    d0 = projector_reference_distance_m(calibration)
    usable = scan.valid & (cos >= min_cos) & (w.max(axis=2) < clip_fraction)
    rho = signal * ((d / d0) ** 2 / np.maximum(cos, min_cos))[..., None]
    return np.where(usable[..., None], rho, np.nan).astype(np.float32)


def with_surface_colour(scan: RangeScan, white: np.ndarray, black: np.ndarray, calibration: RigCalibration,
                        **options) -> RangeScan:
    """``scan`` carrying :func:`surface_colour` (the scan must still be in its camera frame's pixel grid)."""
    return scan.with_colour(surface_colour(white, black, scan, calibration, **options))
