"""The light a real projector puts out for an image: response, leak, flare, colour, coma and defocus.

For the renderer's realism path (:mod:`sim.render.renderer`); the ideal projector (a power law,
one fixed Gaussian) stays in the renderer itself. An image of pixel values becomes relative
linear light (1 at full white) in four steps, each a field of the rig design:

1. response per pixel value (:meth:`sim.rig_config.SimRigConfig.projector_light`): the curve
   (a power law or sRGB), per-channel gain and gamma for RGB images, and the black level
   (light leaking through black pixels, ``projector_black_level`` of white);
2. flare: a fraction ``projector_flare`` of the image's mean light scattered evenly over the
   image by the optics (so a mostly-white pattern lifts its black stripes: finite ANSI
   contrast), normalised so full white stays 1;
3. the asymmetric point spread (:class:`sim.optics.defocus.Coma`, about the principal point) and the in-focus blur
   ``projector_blur_px``;
4. defocus: the image is blurred at a few levels spanning the thin-lens blur over the working
   volume's depth range (:func:`levels`); the renderer samples every level at each camera
   pixel and mixes them by the projector-frame depth of the point it sees
   (:class:`sim.optics.defocus.BlurLevels`).

The levels of one image are cached by the renderer (they depend on the image and the rig only).
"""

from __future__ import annotations

import numpy as np

from sim.optics.defocus import Coma, blur, coc_sigma_px, levels_spanning
from sim.rig_config import SimRigConfig


def linear_light(config: SimRigConfig, image: np.ndarray) -> np.ndarray:
    """Steps 1 and 2: relative light (float32, the image's shape) of a uint8 grey or RGB image."""
    values = np.arange(256, dtype=np.float32) * np.float32(1.0 / 255.0)     # the response as a table
    if image.ndim == 3:
        light = np.stack([config.projector_light(values, channel=c)[image[..., c]] for c in range(3)], axis=-1)
    else:
        light = config.projector_light(values)[image]
    if config.projector_flare > 0:
        mean = light.reshape(-1, light.shape[-1]).mean(axis=0) if light.ndim == 3 else light.mean()
        light = (light + np.float32(config.projector_flare) * mean.astype(np.float32)) \
            * np.float32(1.0 / (1.0 + config.projector_flare))
    return light.astype(np.float32, copy=False)


def defocus_sigma_px(config: SimRigConfig, depth_m: np.ndarray, focal_px: float) -> np.ndarray:
    """Projector blur (its pixels) at projector-frame depths ``depth_m``: thin lens and in-focus blur."""
    if config.projector_f_number <= 0:
        return np.full(np.shape(depth_m), float(config.projector_blur_px))
    focus = config.projector_focus_m or config.projector_working_distance_m()
    aperture = config.projector_focal_mm * 1e-3 / config.projector_f_number
    return coc_sigma_px(depth_m, focal_px=focal_px, aperture_m=aperture, focus_m=focus,
                        base_sigma_px=config.projector_blur_px)


def levels(config: SimRigConfig, focal_px: float) -> np.ndarray:
    """Blur levels (sigma, projector px) covering the working volume's depth range from the projector."""
    d0 = config.projector_working_distance_m()
    reach = 1.3 * max(config.working_radius_m, 0.5 * config.working_height_m)
    sigmas = defocus_sigma_px(config, np.linspace(max(d0 - reach, 0.05), d0 + reach, 64), focal_px)
    return levels_spanning(sigmas, step_px=0.45)


def projector_coma(config: SimRigConfig, projector) -> Coma:
    """The projector lens's coma about its principal point (near the bottom edge on an upward throw)."""
    k = projector.K
    return Coma(projector.shape, (float(k[0, 2]), float(k[1, 2])), config.projector_psf_asymmetry,
                config.projector_psf_tail_px)


def light_levels(config: SimRigConfig, image: np.ndarray, sigmas_px: np.ndarray, coma: Coma) -> list[np.ndarray]:
    """Steps 1-4 for one image: its light blurred at each level of ``sigmas_px``."""
    light = coma.apply(linear_light(config, image))
    return [blur(light, float(s)) for s in sigmas_px]
