"""Defocus and point spread: the thin-lens circle of confusion, blur that varies across the image, coma.

Thin lens (a device focused at ``focus_m`` with an aperture ``aperture_m = focal_m / f_number``):
a point at distance ``z`` is imaged as a disc of diameter, in pixels of a device whose focal
length is ``focal_px``,

    b = aperture_m * focal_px * |1/z - 1/focus_m|

(exact for the image-side geometry when ``z`` and ``focus_m`` are large against the focal
length). A uniform disc of diameter ``b`` has the second moment of a Gaussian of sigma
``b / 4``; that Gaussian, combined in quadrature with the device's in-focus blur (pixel fill,
diffraction, aberrations), is the blur used. For a projector ``z`` is the distance along its
axis to the lit point and the blur is in projector pixels.

Blur varying across an image (:class:`BlurLevels`) is rendered as a blend of the image blurred
uniformly at a few levels: each pixel mixes the two levels bracketing its sigma with weights
that give the mixture exactly the pixel's variance (the mix of two Gaussians of variances
``a^2`` and ``b^2`` in proportions ``1 - w`` and ``w`` has variance ``a^2 + w (b^2 - a^2)``).
Levels are at most ``max_step_px`` apart, so the mixture stays close to one Gaussian; the
levels and weights depend only on the view's geometry and are computed once per view.

Asymmetric point spread (:class:`Coma`): a comatic tail that grows from nothing on the optical
axis to ``asymmetry`` of the light, ``tail_px`` away, in the corners, pointing away from the
centre; it moves edges and corners radially and skews their profiles, so sub-pixel estimators
that assume a symmetric blur are biased, differently for corners and for stripe edges.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

_MIN_SIGMA_PX = 0.05


def coc_sigma_px(distance_m: np.ndarray, *, focal_px: float, aperture_m: float, focus_m: float,
                 base_sigma_px: float = 0.0) -> np.ndarray:
    """Gaussian sigma (px) of a thin lens's blur at ``distance_m`` (any shape), with an in-focus blur."""
    z = np.maximum(np.asarray(distance_m, dtype=np.float64), 1e-6)
    diameter = aperture_m * focal_px * np.abs(1.0 / z - 1.0 / focus_m)
    return np.sqrt((diameter / 4.0) ** 2 + base_sigma_px**2)


def levels_spanning(sigmas_px: np.ndarray, *, step_px: float = 0.3, max_levels: int = 5) -> np.ndarray:
    """Evenly spaced blur levels from the least to the most of ``sigmas_px`` (one if they hardly differ)."""
    lo, hi = float(np.min(sigmas_px)), float(np.max(sigmas_px))
    if hi - lo < 0.05:
        return np.array([0.5 * (lo + hi)])
    return np.linspace(lo, hi, int(min(max_levels, max(2, np.ceil((hi - lo) / step_px) + 1))))


def blur(image: np.ndarray, sigma_px: float) -> np.ndarray:
    """Uniform Gaussian blur (identity below 0.05 px), float32 in and out."""
    if sigma_px < _MIN_SIGMA_PX:
        return image
    return cv2.GaussianBlur(image, (0, 0), float(sigma_px))


@dataclass(eq=False)
class BlurLevels:
    """A few uniform blur levels and, per pixel, the mix of the two that bracket its sigma.

    Attributes
    ----------
    sigmas_px : (L,) float
        The levels (ascending).
    weights : (L, H, W) float32 or None
        Per level, its weight at each pixel (at most two levels weigh on a pixel; they sum to 1).
        None: one level only.
    """

    sigmas_px: np.ndarray
    weights: np.ndarray | None

    @classmethod
    def for_sigmas(cls, sigma_px: np.ndarray, *, step_px: float = 0.3, max_levels: int = 6) -> BlurLevels:
        """Levels covering the per-pixel sigmas ``sigma_px`` ((H, W); NaN where nothing is seen)."""
        s = np.asarray(sigma_px, dtype=np.float64)
        finite = s[np.isfinite(s)]
        return cls.mix(levels_spanning(finite if finite.size else np.zeros(1), step_px=step_px,
                                       max_levels=max_levels), s)

    @classmethod
    def mix(cls, levels: np.ndarray, sigma_px: np.ndarray) -> BlurLevels:
        """Per-pixel weights of given ``levels`` for sigmas ``sigma_px`` (clipped to the levels' range;
        NaN takes the lowest level)."""
        levels = np.asarray(levels, dtype=np.float64)
        if len(levels) == 1:
            return cls(levels, None)
        lo, hi = float(levels[0]), float(levels[-1])
        s = np.asarray(sigma_px, dtype=np.float64)
        s = np.where(np.isfinite(s), s, lo).clip(lo, hi)
        count = len(levels)
        lower = np.clip(np.searchsorted(levels, s, side="right") - 1, 0, count - 2)
        a, b = levels[lower], levels[lower + 1]
        upper_w = ((s**2 - a**2) / (b**2 - a**2)).clip(0.0, 1.0)
        weights = np.zeros((count,) + s.shape, np.float32)
        for level in range(count - 1):
            sel = lower == level
            weights[level][sel] = 1.0 - upper_w[sel]
            weights[level + 1][sel] = upper_w[sel]
        return cls(levels, weights)

    @property
    def single(self) -> bool:
        return self.weights is None

    def blend(self, layers: list[np.ndarray]) -> np.ndarray:
        """Per-pixel mix of ``layers`` (one (H, W) or (H, W, C) image per level, in level order)."""
        if self.single:
            return layers[0]
        out = None
        for layer, w in zip(layers, self.weights):
            term = layer * (w if layer.ndim == 2 else w[..., None])
            out = term if out is None else np.add(out, term, out=out)
        return out.astype(np.float32, copy=False)

    def apply(self, image: np.ndarray) -> np.ndarray:
        """The image blurred by each pixel's own sigma."""
        return self.blend([blur(image, s) for s in self.sigmas_px])


class Coma:
    """An asymmetric point spread that grows across the field, as a lens's coma does.

    At a pixel a distance ``r`` from the optical centre (``rho = r / r_corner``), a fraction
    ``asymmetry * rho`` of the light falls in a tail displaced ``tail_px * rho`` away from the
    centre (a Gaussian of sigma ``tail_px / 2``): none on axis, all of ``asymmetry`` in the
    corners. It moves the centroid of edges and corners radially by ``asymmetry * tail_px * rho^2``
    -- a distortion no odd-power radial model holds -- and skews their profiles, so detectors
    that read the centroid (corner refinement) and the median (a stripe edge against its inverse)
    disagree. Rendered as one separable blur and one remap with maps made once per image size.
    """

    def __init__(self, shape: tuple[int, int], centre_xy: tuple[float, float], asymmetry: float, tail_px: float):
        h, w = shape
        self.asymmetry, self.tail_px = float(asymmetry), float(tail_px)
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
        dx, dy = xs - np.float32(centre_xy[0]), ys - np.float32(centre_xy[1])
        corner = max(np.hypot(x - centre_xy[0], y - centre_xy[1]) for x in (0, w - 1) for y in (0, h - 1))
        rho = np.hypot(dx, dy) / np.float32(corner)
        # The tail of light arriving at pixel p comes from points nearer the centre: sample the
        # blurred image at p - tail * rho * (unit vector away from the centre).
        scale = np.float32(self.tail_px / corner)
        self.map_x, self.map_y = xs - dx * scale, ys - dy * scale
        self.weight = (np.float32(self.asymmetry) * rho).astype(np.float32)

    def apply(self, image: np.ndarray) -> np.ndarray:
        if self.asymmetry <= 0 or self.tail_px <= 0:
            return image
        tail = cv2.remap(cv2.GaussianBlur(image, (0, 0), self.tail_px / 2.0), self.map_x, self.map_y,
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        w = self.weight if image.ndim == 2 else self.weight[..., None]
        return (image + w * (tail - image)).astype(np.float32, copy=False)
