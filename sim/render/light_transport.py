"""Hard-surface light transport and colour for the renderer: specular lobe, subsurface spread, interreflection.

Each effect is off by default and costs nothing then (:func:`surface_maps`
returns None and the renderer keeps its plain Lambertian expression). They are
approximations chosen to stress decoders in the ways real surfaces do, not
physically exact transport; ground truth (depth, projector coordinates, lit)
is unaffected by all of them. Units: radiance relative to full projector white
on albedo 1 at normal incidence at the working distance (as in :mod:`sim.render.renderer`).

Specular lobe (``Material.specular``, ``shininess``; ``object_specular``, ``object_shininess``)
    Blinn-Phong on the projector light: ``L_s = specular * max(n.h, 0) ** shininess
    * peak * (d0 / d)^2 * P``, with ``h`` the unit half-vector between the
    directions to the projector and to the camera and ``P`` the projected
    intensity, where the point is lit. White (dielectric) highlights; at the
    mirror direction with ``specular`` about 0.6 or more a full-white pattern
    saturates the default camera.
Subsurface-like blur (``Material.subsurface_mm``; ``object_subsurface_mm``)
    Light entering the material re-emerges spread around its entry point: the
    projector irradiance ``E = P * peak * cos * (d0/d)^2`` of the material's
    pixels is blurred with a Gaussian of sigma ``subsurface_mm`` on the surface,
    converted to pixels at each pixel's depth (``sigma_px = f * sigma_m / z``;
    two blurs at the material's nearest and farthest depth, blended by
    ``1/z``), before it is multiplied by the albedo. The blur is in the image
    (foreshortening ignored) and normalised to the material's pixels, so light
    does not leak from other surfaces. A stripe edge is then spread by about
    ``subsurface_mm`` (one sigma) on the surface.
Interreflection (``interreflection``, ``interreflection_radius_mm``)
    A low-frequency global-illumination term: the object receives, besides the
    direct light, an indirect irradiance equal to ``interreflection`` times its
    direct projector irradiance averaged with a Gaussian of sigma
    ``interreflection_radius_mm`` (on the surface, at the object's median depth)
    over the object's pixels; the object reflects it with its albedo. So under a
    half-on pattern dark object pixels rise by about ``interreflection`` times
    the local mean of the lit radiance. Computed at reduced resolution.
Colour (``camera_colour``, ``colour_crosstalk``, RGB albedo and textures)
    A colour camera renders three channels with per-channel albedo;
    :func:`crosstalk` mixes a fraction ``x`` of each channel into the other two
    (``(1 - x)`` kept, ``x / 2`` to each neighbour), before the sensor.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from calibration import frames


@dataclass(eq=False)
class SurfaceMaps:
    """Full-image maps of one view for the effects and colour (float32, (H, W) unless noted).

    ``shading``: projector irradiance per unit pattern intensity (peak * cos * (d0/d)^2 where lit);
    ``albedo``: (H, W) grey or (H, W, 3) RGB; ``specular``: the lobe per unit pattern intensity or
    None; ``subsurface``: a :class:`Spread` per material with a subsurface spread;
    ``object_mask`` and ``interreflection_sigma_px`` for the interreflection term.
    """

    shading: np.ndarray
    albedo: np.ndarray
    specular: np.ndarray | None = None
    subsurface: list = field(default_factory=list)
    object_mask: np.ndarray | None = None
    interreflection: float = 0.0
    interreflection_sigma_px: float = 0.0


def textured_albedo(world, gid: np.ndarray, p_cam: np.ndarray, tt_from_cam: np.ndarray,
                    albedo: np.ndarray) -> None:
    """Overwrite ``albedo`` (K,) with the grey albedo of textured materials (not the board's print)."""
    for geometry, material in world.materials.items():
        if material.texture is None or geometry == world.board_id:
            continue
        sel = gid == geometry
        if sel.any():
            albedo[sel] = material.albedo_grey(frames.apply(tt_from_cam, p_cam[sel]))


def surface_maps(world, g, *, cos: np.ndarray, l_cam: np.ndarray, dist: np.ndarray, d0: float,
                 focal_px: float, tt_from_cam: np.ndarray) -> SurfaceMaps | None:
    """The maps the effects and colour need for view ``g``, or None when all are off (the fast path)."""
    cfg = world.config
    if not (cfg.camera_colour or cfg.interreflection > 0
            or any(m.specular > 0 or m.subsurface_mm > 0 for m in world.materials.values())):
        return None
    present = {int(i) for i in np.unique(g.geometry_id)}
    mats = {i: m for i, m in world.materials.items() if i in present}
    specular = any(m.specular > 0 for m in mats.values())
    falloff = cfg.projector_peak * (d0 / dist) ** 2
    maps = SurfaceMaps(shading=g.image(np.where(g.lit, cos * falloff, 0.0).astype(np.float32), 0.0),
                       albedo=g.image(g.albedo.astype(np.float32), 0.0))
    if cfg.camera_colour:
        rgb = np.repeat(g.albedo[:, None], 3, axis=1)
        for geometry, m in mats.items():
            if geometry != world.board_id and (m.is_colour or m.texture is not None):
                sel = g.geometry_id == geometry
                rgb[sel] = m.albedo_rgb(frames.apply(tt_from_cam, g.points_camera[sel]))
        g.albedo_rgb = rgb
        maps.albedo = g.image(rgb.astype(np.float32), 0.0)
        g.ambient_term = g.image((rgb * cfg.ambient * cfg.projector_peak).astype(np.float32), 0.0)
    if specular:
        to_cam = -g.points_camera / np.linalg.norm(g.points_camera, axis=1)[:, None]
        h = to_cam + l_cam
        h /= np.linalg.norm(h, axis=1)[:, None]
        n_dot_h = np.clip(np.einsum("ij,ij->i", g.normals_camera, h), 0.0, 1.0)
        lobe = np.zeros(len(g.index))
        for geometry, m in mats.items():
            sel = (g.geometry_id == geometry) & g.lit
            if m.specular > 0:
                lobe[sel] = m.specular * n_dot_h[sel] ** m.shininess * falloff[sel]
        maps.specular = g.image(lobe.astype(np.float32), 0.0)
    depth = g.points_camera[:, 2]
    for geometry, m in mats.items():
        if m.subsurface_mm > 0:
            sel = g.geometry_id == geometry
            z_near, z_far = float(depth[sel].min()), float(depth[sel].max())
            s_near = focal_px * m.subsurface_mm * 1e-3 / z_near
            s_far = focal_px * m.subsurface_mm * 1e-3 / z_far
            w = np.zeros(len(depth))
            if z_far > z_near:
                w[sel] = (1 / depth[sel] - 1 / z_far) / (1 / z_near - 1 / z_far)
            maps.subsurface.append(Spread(g.image(sel.astype(np.float32), 0.0), s_near, s_far,
                                          g.image(w.astype(np.float32), 0.0)))
    if cfg.interreflection > 0:
        sel = g.geometry_id == world.object_id
        if sel.any():
            maps.object_mask = g.image(sel.astype(np.float32), 0.0)
            maps.interreflection = float(cfg.interreflection)
            maps.interreflection_sigma_px = (focal_px * cfg.interreflection_radius_mm * 1e-3
                                             / float(np.median(depth[sel])))
    return maps


class Spread:
    """One material's subsurface spread: its pixel mask, the sigmas at its nearest and farthest depth,
    the per-pixel weight of the near one, and the blurred masks that normalise (cached per view)."""

    def __init__(self, mask: np.ndarray, sigma_near_px: float, sigma_far_px: float, near_weight: np.ndarray):
        self.mask, self.sigma_near_px, self.sigma_far_px = mask, sigma_near_px, sigma_far_px
        self.near_weight = near_weight
        self.single = abs(sigma_near_px - sigma_far_px) < 0.02 * sigma_near_px
        self.inv_near = _inverse_blur(mask, sigma_near_px)
        self.inv_far = None if self.single else _inverse_blur(mask, sigma_far_px)


def _inverse_blur(mask: np.ndarray, sigma_px: float) -> np.ndarray:
    return 1.0 / np.maximum(cv2.GaussianBlur(mask, (0, 0), sigma_px), np.float32(1e-6))


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Elementwise product broadcasting (H, W) against (H, W, 3)."""
    if a.ndim == 2 and b.ndim == 3:
        return a[..., None] * b
    if a.ndim == 3 and b.ndim == 2:
        return a * b[..., None]
    return a * b


def _add(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Elementwise sum broadcasting (H, W) against (H, W, 3)."""
    if a.ndim == 2 and b.ndim == 3:
        return a[..., None] + b
    if a.ndim == 3 and b.ndim == 2:
        return a + b[..., None]
    return a + b


def subsurface_blur(irradiance: np.ndarray, spread: Spread) -> np.ndarray:
    """Irradiance spread within a material's pixels by a depth-dependent Gaussian (normalised convolution)."""
    masked = _mul(irradiance, spread.mask)
    blurred = _mul(cv2.GaussianBlur(masked, (0, 0), spread.sigma_near_px), spread.inv_near)
    if not spread.single:
        far = _mul(cv2.GaussianBlur(masked, (0, 0), spread.sigma_far_px), spread.inv_far)
        blurred = far + _mul(blurred - far, spread.near_weight)
    inside = spread.mask > 0
    return np.where(inside[..., None] if irradiance.ndim == 3 else inside, blurred, irradiance)


def interreflected(irradiance: np.ndarray, mask: np.ndarray, fraction: float, sigma_px: float) -> np.ndarray:
    """Indirect irradiance: ``fraction`` times the wide Gaussian mean of ``irradiance`` over ``mask``."""
    h, w = mask.shape
    step = max(1, int(sigma_px / 4))
    size = (max(1, w // step), max(1, h // step))
    num = cv2.resize(_mul(irradiance, mask), size, interpolation=cv2.INTER_AREA)
    den = cv2.resize(mask, size, interpolation=cv2.INTER_AREA)
    sigma = max(sigma_px / step, 0.5)
    num = cv2.GaussianBlur(num, (0, 0), sigma)
    den = cv2.GaussianBlur(den, (0, 0), sigma)
    mean = _mul(num, 1.0 / np.maximum(den, 1e-6))
    mean = cv2.resize(mean, (w, h), interpolation=cv2.INTER_LINEAR)
    return _mul(mean, mask * np.float32(fraction))


def radiance(g, light: np.ndarray | None, cfg) -> np.ndarray:
    """Radiance of a view with the effects on; ``light`` is the projector pattern sampled per pixel or None."""
    s = g.surface
    ambient = g.ambient_term
    if light is None:
        return ambient.copy()
    irradiance = _mul(light, s.shading)
    for spread in s.subsurface:
        irradiance = subsurface_blur(irradiance, spread)
    out = _mul(irradiance, s.albedo)
    if s.specular is not None:
        out = _add(out, _mul(light, s.specular))
    if s.interreflection > 0:
        indirect = interreflected(irradiance, s.object_mask, s.interreflection, s.interreflection_sigma_px)
        out = _add(out, _mul(indirect, s.albedo))
    return _add(out, ambient).astype(np.float32, copy=False)


def crosstalk(radiance: np.ndarray, fraction: float) -> np.ndarray:
    """Mix a fraction of each colour channel into the other two (rows of the mixing matrix sum to 1)."""
    m = np.full((3, 3), fraction / 2.0, np.float32)
    np.fill_diagonal(m, 1.0 - fraction)
    return (radiance @ m.T).astype(np.float32)
