"""The camera sensor's fixed patterns and exposure timing, for the renderer's realism path.

Fixed patterns (drawn once per camera from the rig's seed, like a real sensor's; they do not
change from frame to frame, so averaging frames does not remove them):

* vignetting: relative illumination ``(1 + a rho^2)^-2`` (the cos^4 law's shape), ``rho`` the
  distance from the principal point over the distance to the farthest corner, ``a`` such that
  the corners get ``1 - camera_vignetting`` of the centre's light;
* photo-response non-uniformity: a per-pixel gain, mean 1, std ``camera_prnu``;
* dark-signal non-uniformity: a fixed offset in electrons per pixel (std ``camera_dsnu_e``) plus
  a per-column part (std a third of it), as CMOS column amplifiers add.

Exposure timing (:func:`row_weights`): a global shutter exposes every row over
``[t0, t0 + exposure]``; a rolling shutter starts row ``r`` at ``t0 + r * readout / H``. Where
the projector's output changes during a frame (a projector that is not blocking,
:class:`sim.world.scene.ProjectorState`), each row sees each image for the part of its exposure
the image was on, so a frame taken too early after ``show()`` is a blend, split by rows on a
rolling shutter -- the frames a measured latency tells the capture to discard.
"""

from __future__ import annotations

import numpy as np

from sim.rig_config import SimRigConfig


def fixed_patterns(config: SimRigConfig, camera, *, seed: int, stream: int) -> tuple[np.ndarray | None,
                                                                                    np.ndarray | None]:
    """``(gain, offset_e)`` maps (H, W) float32 of a camera (None where the effect is off)."""
    h, w = camera.shape
    gain = None
    if config.camera_vignetting > 0:
        k = camera.K
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
        dx, dy = xs - np.float32(k[0, 2]), ys - np.float32(k[1, 2])
        corner = max(np.hypot(c[0] - k[0, 2], c[1] - k[1, 2]) for c in ((0, 0), (w - 1, 0), (0, h - 1), (w - 1, h - 1)))
        a = (1.0 - config.camera_vignetting) ** -0.5 - 1.0
        gain = (1.0 + np.float32(a) * (dx * dx + dy * dy) / np.float32(corner**2)) ** -2
    rng = np.random.default_rng([int(seed), int(stream), 41])
    if config.camera_prnu > 0:
        prnu = 1.0 + config.camera_prnu * rng.standard_normal((h, w), dtype=np.float32)
        gain = prnu if gain is None else gain * prnu
    offset = None
    if config.camera_dsnu_e > 0:
        offset = (config.camera_dsnu_e * (rng.standard_normal((h, w), dtype=np.float32)
                                          + rng.standard_normal((1, w), dtype=np.float32) / 3.0)).astype(np.float32)
    return (None if gain is None else gain.astype(np.float32)), offset


def row_weights(config: SimRigConfig, height: int, start_s: float, exposure_s: float,
                states: list[tuple[object, float]]) -> list[tuple[object, np.ndarray | None]]:
    """The share of each row's exposure that each projector state was on; None for a whole frame.

    ``states`` are ``(state, until_s)`` pairs in time order (:meth:`World.projector_states`), each
    ``state`` having ``on_s``. States with no share are dropped.
    """
    if len(states) == 1:
        return [(states[0][0], None)]
    rows = np.arange(height, dtype=np.float64)
    begin = start_s + (rows * (config.camera_readout_s / height) if config.camera_shutter == "rolling"
                       else np.zeros(height))
    end = begin + exposure_s
    out = []
    for state, until in states:
        share = (np.minimum(end, until) - np.maximum(begin, state.on_s)).clip(0.0) / exposure_s
        if share.max() > 1e-9:
            out.append((state, share.astype(np.float32)))
    if len(out) == 1 and out[0][1].min() > 1.0 - 1e-6:
        return [(out[0][0], None)]
    return out
