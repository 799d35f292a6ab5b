"""Surface materials of the simulated world: albedo (grey or RGB), a specular lobe, subsurface spread, texture.

One :class:`Material` per geometry id (object, platform, board) lives in
``World.materials``. The renderer's reflectance model is described in
:mod:`sim.render.renderer` and :mod:`sim.render.light_transport`; this module only says what a
surface is made of.

Colour: albedo is a reflectance per linear RGB channel. A monochrome camera sees
the luminance-weighted albedo (Rec. 709 / sRGB weights :data:`LUMINANCE`).

:func:`colour_patches` is a procedural multi-coloured texture (patches of
saturated and pastel colours a few centimetres across) for colour decoders.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Linear RGB luminance weights (Rec. 709): what a monochrome sensor integrates.
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])

#: A texture maps points (K, 3) in its surface's frame to albedo (K,) or (K, 3).
Texture = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Material:
    """What a surface is made of.

    Parameters
    ----------
    albedo : float or (r, g, b)
        Diffuse (Lambertian) reflectance in [0, 1], grey or per linear RGB channel.
        Ignored where ``texture`` is given.
    specular : float
        Peak of the Blinn-Phong specular lobe (white, on the projector light), 0 for matte.
        The lobe is ``specular * (n . h) ** shininess``; 1 at the mirror direction
        is as bright as a white Lambertian surface lit head-on, so it saturates the camera.
    shininess : float
        Blinn-Phong exponent (larger is a tighter highlight).
    subsurface_mm : float
        Spread (Gaussian sigma, mm on the surface) of projected light inside the
        material before it leaves again (see :mod:`sim.render.light_transport`); 0 for none.
    texture : callable or None
        ``texture(points) -> albedo`` with ``points`` (K, 3) in the surface's own
        frame (turntable frame for the object and the platform, board frame for a
        board) and albedo (K,) grey or (K, 3) RGB.
    """

    albedo: float | tuple[float, float, float] = 0.75
    specular: float = 0.0
    shininess: float = 40.0
    subsurface_mm: float = 0.0
    texture: Texture | None = None

    def __post_init__(self) -> None:
        a = np.asarray(self.albedo, dtype=float)
        if a.shape not in ((), (3,)) or not ((a >= 0) & (a <= 1)).all():
            raise ValueError(f"albedo must be a number or an (r, g, b) triple in [0, 1], got {self.albedo!r}")
        if self.specular < 0 or self.shininess <= 0 or self.subsurface_mm < 0:
            raise ValueError(f"need specular >= 0, shininess > 0, subsurface_mm >= 0; got {self.specular}, "
                             f"{self.shininess}, {self.subsurface_mm}")

    @property
    def is_colour(self) -> bool:
        """The albedo is an RGB triple (a textured material may still return RGB; see :meth:`albedo_rgb`)."""
        return np.ndim(self.albedo) == 1

    def albedo_rgb(self, points: np.ndarray) -> np.ndarray:
        """Albedo per point, (K, 3) linear RGB (grey albedo repeated)."""
        a = self.texture(points) if self.texture is not None else np.asarray(self.albedo, dtype=float)
        a = np.asarray(a, dtype=float)
        if a.ndim == 0:
            return np.broadcast_to(a, (len(points), 3)).copy()
        if a.ndim == 1 and a.shape == (3,) and self.texture is None:
            return np.broadcast_to(a, (len(points), 3)).copy()
        return a if a.ndim == 2 else np.repeat(a[:, None], 3, axis=1)

    def albedo_grey(self, points: np.ndarray) -> np.ndarray:
        """Albedo per point as a monochrome sensor sees it, (K,) (luminance-weighted if RGB)."""
        if self.texture is None and not self.is_colour:
            return np.full(len(points), float(self.albedo))
        a = self.albedo_rgb(points) if self.texture is None else np.asarray(self.texture(points), dtype=float)
        return a if a.ndim == 1 else a @ LUMINANCE


def luminance(albedo: float | tuple[float, float, float]) -> float:
    """The grey albedo a monochrome sensor sees for a grey or RGB albedo."""
    a = np.asarray(albedo, dtype=float)
    return float(a) if a.ndim == 0 else float(a @ LUMINANCE)


# Saturated and pastel colours (linear RGB reflectance) for the procedural patches.
_PALETTE = np.array([
    [0.70, 0.06, 0.05], [0.06, 0.55, 0.08], [0.05, 0.10, 0.65], [0.75, 0.65, 0.05],
    [0.05, 0.55, 0.60], [0.60, 0.06, 0.55], [0.80, 0.35, 0.04],
    [0.85, 0.60, 0.60], [0.60, 0.82, 0.60], [0.60, 0.65, 0.88], [0.85, 0.82, 0.55],
    [0.80, 0.80, 0.80], [0.15, 0.15, 0.15],
])


def colour_patches(*, patch_m: float = 0.03, seed: int = 0) -> Texture:
    """A procedural texture of colour patches about ``patch_m`` across.

    Space is cut into cubes of side ``patch_m`` (offset per seed); each cube gets
    a colour from a fixed palette of saturated and pastel reflectances, chosen by
    hashing the cube's integer coordinates, so any surface crossing it shows
    patches with sharp colour boundaries. Returns ``texture(points (K, 3)) -> (K, 3)``.
    """
    if patch_m <= 0:
        raise ValueError(f"patch_m must be positive, got {patch_m}")
    rng = np.random.default_rng([int(seed), 7])
    offset = rng.random(3) * patch_m
    primes = np.array([73856093, 19349663, 83492791], dtype=np.int64)

    def texture(points: np.ndarray) -> np.ndarray:
        cell = np.floor((np.asarray(points, float) + offset) / patch_m).astype(np.int64)
        h = np.bitwise_xor.reduce(cell * primes, axis=-1) + int(seed) * 2654435761
        return _PALETTE[np.abs(h) % len(_PALETTE)]

    return texture
