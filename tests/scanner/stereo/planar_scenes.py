"""Random piecewise-planar colour scenes for tuning stereo on data like Middlebury's Teddy without Teddy.

A scene is a slanted background, a strongly slanted "floor" across the lower part of the image and
a few slanted boxes, discs and triangles in front of it. Each surface has a base colour and a
grey texture of its own strength: many are weak (a few grey levels against 2 of noise, as painted
walls and cloth), some strong. Each plane's texture is fixed to the plane in left-image
coordinates and warped into the right view by the plane's disparity map (the homography of a
rectified pair), so the truth is exact: the left disparity of the visible plane everywhere, and
the occlusion mask (left pixels whose point the right view does not see). Seeded: ``scene(seed)``
is the same pair every time.

Used by ``benchmarks/stereo_data.py`` (the tuning set of the default matcher) and by the tests of
slanted-plane refinement.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tests.scanner.stereo.synth import Layer, _sample, _texture


@dataclass(eq=False)
class PlanarScene:
    left: np.ndarray          # (H, W, 3) uint8 RGB
    right: np.ndarray
    disparity: np.ndarray     # (H, W) float32 truth for the left view
    occluded: np.ndarray      # (H, W) bool
    labels: np.ndarray        # (H, W) int: which surface each left pixel sees
    max_disp: int


@dataclass(frozen=True)
class _Surface:
    layer: Layer
    colour: tuple[float, float, float]
    triangle: tuple[tuple[float, float], ...] | None = None

    def covers(self, x, y):
        ok = self.layer.covers(x, y)
        if self.triangle is not None:
            (x0, y0), (x1, y1), (x2, y2) = self.triangle
            s = [(xb - xa) * (y - ya) - (yb - ya) * (x - xa) for (xa, ya), (xb, yb) in
                 (((x0, y0), (x1, y1)), ((x1, y1), (x2, y2)), ((x2, y2), (x0, y0)))]
            ok &= ((s[0] >= 0) & (s[1] >= 0) & (s[2] >= 0)) | ((s[0] <= 0) & (s[1] <= 0) & (s[2] <= 0))
        return ok


def _plane(rng, centre_disp: float, slope: float, cx: float, cy: float, extent: float, lo: float, hi: float):
    """``a, b, c`` of a plane through ``centre_disp`` at (cx, cy) with gradients up to ``slope`` px/px,
    kept within ``lo..hi`` over a radius ``extent``."""
    b, c = rng.uniform(-slope, slope, 2)
    span = (abs(b) + abs(c)) * extent
    if span > 0:
        k = min(1.0, 0.95 * min(centre_disp - lo, hi - centre_disp) / span)
        b, c = b * k, c * k
    return float(centre_disp - b * cx - c * cy), float(b), float(c)


def _strength(rng) -> tuple[float, float]:
    """Contrast and feature size of a surface's texture: weak and coarse half the time."""
    if rng.uniform() < 0.5:
        return float(rng.uniform(0.03, 0.12)), float(rng.uniform(3.0, 8.0))
    return float(rng.uniform(0.25, 0.9)), float(rng.uniform(1.2, 4.0))


def _colour(rng) -> tuple[float, float, float]:
    return tuple(float(v) for v in rng.uniform(0.35, 1.0, 3))


def scene(seed: int, size: tuple[int, int] = (200, 260), *, max_disp: int = 48, objects: int = 5,
          noise: float = 2.0) -> PlanarScene:
    """A random piecewise-planar pair (see the module docstring)."""
    rng = np.random.default_rng(seed)
    h, w = size
    hi = max_disp - 3.0
    surfaces = []
    contrast, tex = _strength(rng)
    surfaces.append(_Surface(Layer(*_plane(rng, float(rng.uniform(5, 10)), 0.03, w / 2, h / 2, w / 2, 1.0, 14.0),
                                   seed=seed * 100, texture_px=tex, contrast=contrast), _colour(rng)))
    # The floor: disparity growing towards the bottom of the image, as a ground plane does.
    y0 = float(rng.uniform(0.45, 0.7) * h)
    d0 = float(rng.uniform(8, 14))
    cf = float(rng.uniform(0.06, 0.14))
    cf = min(cf, (hi * 0.7 - d0) / (h - y0))
    bf = float(rng.uniform(-0.02, 0.02))
    contrast, tex = _strength(rng)
    surfaces.append(_Surface(Layer(d0 - cf * y0 - bf * w / 2, bf, cf, box=(-64, y0, w + 64, h + 1), seed=seed * 100 + 1,
                                   texture_px=tex, contrast=contrast), _colour(rng)))
    for k in range(objects):
        cx, cy = rng.uniform(0.1, 0.9) * w, rng.uniform(0.1, 0.85) * h
        r = float(rng.uniform(0.1, 0.22) * min(h, w))
        a, b, c = _plane(rng, float(rng.uniform(16, hi - 2)), 0.15, cx, cy, 1.5 * r, 15.0, hi)
        contrast, tex = _strength(rng)
        kind = k % 3
        geometry = {}
        triangle = None
        if kind == 0:
            ar = rng.uniform(0.6, 1.6)
            geometry["box"] = (cx - r * ar, cy - r / ar, cx + r * ar, cy + r / ar)
        elif kind == 1:
            geometry["disc"] = (cx, cy, r)
        else:
            angles = rng.uniform(0, 2 * np.pi) + np.array([0, 2.1, 4.2]) + rng.uniform(-0.3, 0.3, 3)
            triangle = tuple((float(cx + 1.4 * r * np.cos(t)), float(cy + 1.4 * r * np.sin(t))) for t in angles)
        surfaces.append(_Surface(Layer(a, b, c, seed=seed * 100 + 2 + k, texture_px=tex, contrast=contrast,
                                       **geometry), _colour(rng), triangle))
    return _render(surfaces, size, rng, noise, max_disp)


def _render(surfaces, size, rng, noise, max_disp) -> PlanarScene:
    h, w = size
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    texs = [_texture(s.layer, size) for s in surfaces]
    best = np.full((h, w), -np.inf)
    labels = np.full((h, w), -1)
    left = np.zeros((h, w, 3), np.float32)
    for i, s in enumerate(surfaces):
        d = s.layer.disparity(xs, ys)
        sel = s.covers(xs, ys) & (d > best)
        best[sel] = d[sel]
        labels[sel] = i
        left[sel] = _sample(texs[i], xs, ys)[sel][:, None] * np.float32(s.colour)
    rbest = np.full((h, w), -np.inf)
    right = np.zeros((h, w, 3), np.float32)
    for i, s in enumerate(surfaces):
        L = s.layer
        x_left = (xs + L.a + L.c * ys) / (1.0 - L.b)
        d = L.disparity(x_left, ys)
        sel = s.covers(x_left, ys) & (d > rbest)
        rbest[sel] = d[sel]
        right[sel] = _sample(texs[i], x_left, ys)[sel][:, None] * np.float32(s.colour)
    xr = np.round(xs - best).astype(int)
    inside = (xr >= 0) & (xr < w)
    seen = np.full((h, w), -np.inf)
    seen[inside] = rbest[ys[inside].astype(int), xr[inside]]
    occluded = ~inside | (seen > best + 0.5)
    gain = float(rng.uniform(0.9, 1.08))

    def finish(img, g):
        img = cv2.GaussianBlur(img, (0, 0), 0.6) * g + rng.normal(0, noise, img.shape)
        return np.clip(np.round(img), 0, 255).astype(np.uint8)

    return PlanarScene(finish(left, 1.0), finish(right, gain), best.astype(np.float32), occluded, labels, max_disp)
