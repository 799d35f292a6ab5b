"""Colour error of a coloured mesh against the true surface colour, in CIELAB.

Each vertex is compared with the simulator's true albedo (linear RGB
reflectance) at the nearest point of the true surface. Both are taken to CIE
1976 L*a*b* (sRGB primaries, D65 white; a reflectance of 1 in every channel is
L* = 100) and their distance is ΔE*ab (CIE76): about 1 is a just noticeable
difference, 2-10 is perceptible at a glance, two colours of the palette used
by the simulator's patches differ by 13-153 (median 71).

The mesh's colours are reflectances up to one unknown brightness factor (the
exposure: :mod:`scanner.geometry.surface_colour`), so the error is reported
twice: as stored, and after the one scalar gain (the same for every vertex and
channel: a lightness, not a colour, correction) that best matches the truth,
which is reported too. The gain is the median ratio of true to estimated
luminance, robust to the vertices that straddle a patch boundary.

CIE76 rather than CIEDE2000: it needs no library (scikit-image and
colour-science would be new dependencies for one formula) and, for the large
errors it has to tell apart here (a patch coloured as its neighbour), the two
agree on the order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import open3d as o3d

from scanner.io.srgb import srgb8_to_linear

#: Linear sRGB (D65) to CIE XYZ.
_RGB_TO_XYZ = np.array([[0.4124564, 0.3575761, 0.1804375],
                        [0.2126729, 0.7151522, 0.0721750],
                        [0.0193339, 0.1191920, 0.9503041]])
_WHITE_XYZ = _RGB_TO_XYZ.sum(axis=1)
_LUMINANCE = _RGB_TO_XYZ[1]


def linear_rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """CIE L*a*b* (D65) of linear sRGB values (N, 3) (1 in every channel is L* = 100)."""
    xyz = np.asarray(rgb, dtype=np.float64) @ _RGB_TO_XYZ.T / _WHITE_XYZ
    eps = (6 / 29) ** 3
    f = np.where(xyz > eps, np.cbrt(np.maximum(xyz, 0)), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[:, 1] - 16, 500 * (f[:, 0] - f[:, 1]), 200 * (f[:, 1] - f[:, 2])], axis=1)


def delta_e76(lab_a: np.ndarray, lab_b: np.ndarray) -> np.ndarray:
    """CIE76 colour difference ΔE*ab, (N,)."""
    return np.linalg.norm(np.asarray(lab_a) - np.asarray(lab_b), axis=1)


@dataclass(frozen=True)
class ColourReport:
    """Colour error of a mesh's vertices against the true albedo (ΔE*ab, CIE76, CIELAB D65).

    Attributes
    ----------
    vertices : int
        Vertices compared (those within ``max_distance_m`` of the true surface).
    exposure_gain : float
        The one brightness factor applied to every vertex before the ``delta_e_*`` figures.
    delta_e_median, delta_e_p90 : float
        After the gain.
    delta_e_median_as_stored, delta_e_p90_as_stored : float
        Of the colours as the mesh stores them.
    chroma_error_median : float
        Median distance in the a*b* plane only (hue and saturation, not lightness), after the gain.
    colour_space, against : str
        What was compared with what (for the report).
    """

    vertices: int
    exposure_gain: float
    delta_e_median: float
    delta_e_p90: float
    delta_e_median_as_stored: float
    delta_e_p90_as_stored: float
    chroma_error_median: float
    colour_space: str = "CIELAB (D65, sRGB primaries), CIE76 delta E*ab"
    against: str = "the simulator's true albedo (linear RGB reflectance) at the nearest true surface point"

    def to_dict(self) -> dict:
        return asdict(self)


def evaluate_colour(vertices: np.ndarray, colours: np.ndarray, truth_vertices: np.ndarray,
                    truth_triangles: np.ndarray, albedo_at: Callable[[np.ndarray], np.ndarray], *,
                    max_distance_m: float | None = None) -> ColourReport | None:
    """Compare vertex colours (V, 3) uint8 sRGB with ``albedo_at(points)`` on the true surface.

    ``max_distance_m`` leaves out vertices further than that from the true surface (their colour
    belongs to no true point); None keeps all. Returns None if no vertex is left.
    """
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(truth_vertices, dtype=np.float32)),
                        o3d.core.Tensor(np.asarray(truth_triangles, dtype=np.uint32)))
    query = np.asarray(vertices, dtype=np.float32)
    closest = scene.compute_closest_points(o3d.core.Tensor(query))["points"].numpy().astype(np.float64)
    keep = np.ones(len(query), dtype=bool)
    if max_distance_m is not None:
        keep = np.linalg.norm(closest - query, axis=1) <= max_distance_m
    if not keep.any():
        return None
    truth = np.asarray(albedo_at(closest[keep]), dtype=np.float64)
    estimate = srgb8_to_linear(np.asarray(colours)[keep])
    lum_true, lum_est = truth @ _LUMINANCE, estimate @ _LUMINANCE
    ok = lum_est > 1e-4
    gain = float(np.median(lum_true[ok] / lum_est[ok])) if ok.any() else 1.0
    lab_true = linear_rgb_to_lab(truth)
    lab_raw = linear_rgb_to_lab(estimate)
    lab = linear_rgb_to_lab(estimate * gain)
    de_raw, de = delta_e76(lab_raw, lab_true), delta_e76(lab, lab_true)
    chroma = np.linalg.norm(lab[:, 1:] - lab_true[:, 1:], axis=1)
    return ColourReport(int(keep.sum()), gain, float(np.median(de)), float(np.percentile(de, 90)),
                        float(np.median(de_raw)), float(np.percentile(de_raw, 90)), float(np.median(chroma)))
