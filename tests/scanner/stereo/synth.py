"""Synthetic rectified pairs with known disparity: textured layers (slanted planes, discs) in front
of a textured slanted background, rendered into both views with occlusion.

Each layer has a disparity plane ``d(x, y) = a + b x + c y`` (``x``, ``y``: left-image pixel) and
a texture; a left pixel sees the nearest (largest disparity) layer covering it, a right pixel
``xr`` the nearest layer whose surface lands there (``x - d(x, y) = xr``, solved exactly for a
plane). The truth is the left disparity of the visible layer, with the left pixels whose point
is hidden from the right view (occluded) marked.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Layer:
    """A planar layer: disparity ``a + b x + c y`` over its support (a mask function in left pixels)."""

    a: float
    b: float = 0.0
    c: float = 0.0
    box: tuple[float, float, float, float] | None = None      # x0, y0, x1, y1 (None: everywhere)
    disc: tuple[float, float, float] | None = None            # cx, cy, r
    seed: int = 0
    texture_px: float = 1.5                                    # feature size of its texture
    contrast: float = 1.0
    period_px: float = 0.0                                     # >0: a repetitive stripe texture instead

    def disparity(self, x, y):
        return self.a + self.b * x + self.c * y

    def covers(self, x, y):
        ok = np.ones(np.broadcast(x, y).shape, bool)
        if self.box is not None:
            x0, y0, x1, y1 = self.box
            ok &= (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
        if self.disc is not None:
            cx, cy, r = self.disc
            ok &= (x - cx) ** 2 + (y - cy) ** 2 < r * r
        return ok


def _texture(layer: Layer, size: tuple[int, int], upsample: int = 4) -> np.ndarray:
    """A texture image in left-pixel coordinates, ``upsample`` samples a pixel (for sub-pixel sampling)."""
    h, w = size
    H, W = h * upsample, (w + 64) * upsample
    if layer.period_px > 0:
        x = np.arange(W) / upsample
        row = 0.5 + 0.45 * np.sign(np.sin(2 * np.pi * x / layer.period_px))
        return np.broadcast_to(row[None, :], (H, W)).astype(np.float32) * 255 * layer.contrast
    rng = np.random.default_rng(layer.seed)
    noise = rng.normal(size=(H, W)).astype(np.float32)
    sigma = layer.texture_px * upsample / 2
    t = cv2.GaussianBlur(noise, (0, 0), sigma)
    t = (t - t.mean()) / (t.std() + 1e-9)
    return np.clip(128 + 60 * layer.contrast * t, 0, 255).astype(np.float32)


def _sample(tex: np.ndarray, x: np.ndarray, y: np.ndarray, upsample: int = 4) -> np.ndarray:
    mx = ((x + 32) * upsample).astype(np.float32)
    my = (y * upsample).astype(np.float32)
    return cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


@dataclass(eq=False)
class SynthPair:
    left: np.ndarray          # (H, W) uint8
    right: np.ndarray
    disparity: np.ndarray     # (H, W) float32, left view
    occluded: np.ndarray      # (H, W) bool: left pixels not visible in the right view
    max_disp: int


def render_pair(layers: list[Layer], size: tuple[int, int] = (120, 160), *, noise: float = 1.0, seed: int = 0,
                gain_right=1.0, offset_right: float = 0.0) -> SynthPair:
    """The pair seen through ``layers`` (first = background, covering everything); the right image is
    multiplied by ``gain_right`` (a number or an array broadcasting to the image, e.g. vignetting) and
    offset by ``offset_right`` grey levels."""
    h, w = size
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    texs = [_texture(layer, size) for layer in layers]
    # Left view: nearest covering layer.
    best = np.full((h, w), -np.inf)
    left = np.zeros((h, w), np.float32)
    which = np.full((h, w), -1)
    for i, layer in enumerate(layers):
        d = layer.disparity(xs, ys)
        sel = layer.covers(xs, ys) & (d > best)
        best[sel] = d[sel]
        which[sel] = i
        left[sel] = _sample(texs[i], xs, ys)[sel]
    # Right view: for each layer, the left x landing on each right pixel.
    rbest = np.full((h, w), -np.inf)
    right = np.zeros((h, w), np.float32)
    for i, layer in enumerate(layers):
        x_left = (xs + layer.a + layer.c * ys) / (1.0 - layer.b)      # x - (a + b x + c y) = xr
        d = layer.disparity(x_left, ys)
        sel = layer.covers(x_left, ys) & (d > rbest)
        rbest[sel] = d[sel]
        right[sel] = _sample(texs[i], x_left, ys)[sel]
    # Occlusion: the right pixel a left pixel maps to sees something nearer.
    xr = np.round(xs - best).astype(int)
    inside = (xr >= 0) & (xr < w)
    seen = np.full((h, w), -np.inf)
    seen[inside] = rbest[ys[inside].astype(int), xr[inside]]
    occluded = ~inside | (seen > best + 0.5)
    rng = np.random.default_rng(seed)
    def finish(img, gain, offset=0.0):
        img = img * gain + offset + rng.normal(0, noise, img.shape)
        return np.clip(np.round(img), 0, 255).astype(np.uint8)
    return SynthPair(finish(left, 1.0), finish(right, gain_right, offset_right), best.astype(np.float32), occluded,
                     int(np.ceil(best.max())) + 2)


def slanted_scene(size=(120, 160), *, seed: int = 0) -> SynthPair:
    """A slanted background, a slanted rectangle and a fronto-parallel disc in front (occlusion edges)."""
    h, w = size
    layers = [Layer(8.0, 0.02, 0.01, seed=seed),
              Layer(14.0, -0.03, 0.02, box=(0.25 * w, 0.2 * h, 0.6 * w, 0.75 * h), seed=seed + 1),
              Layer(20.0, disc=(0.72 * w, 0.55 * h, 0.16 * w), seed=seed + 2)]
    return render_pair(layers, size, seed=seed)
