"""Rig profiles: how hard the simulated rig is, as values of the rig design's realism parameters.

Every effect is a field of :class:`~sim.rig_config.SimRigConfig` (so each can be switched on
alone, ``--rig-option NAME=VALUE``); a profile only chooses values:

``ideal``
    The field defaults: the renderer as it was before any realism (OpenCV's five-coefficient
    lenses, a symmetric fixed blur, a linear projector with infinite contrast and its principal
    point in the middle, a blocking projector, a uniform sensor, a perfect axis, an exact flat
    board). Frames are bit-identical to that renderer's.
``realistic``
    A desktop rig built with care from good consumer parts: lenses with higher-order, decentring
    and thin-prism distortion (a five-coefficient fit leaves ~0.04 px RMS on the camera, ~0.07 px
    on the projector); camera at f/2.8 and projector at f/2.4 focused on the turntable axis, a
    slight comatic tail; a DLP-like projector throwing upwards (principal point at 95% of the
    image height), sRGB response, 1% light leak, 0.5% flare, channel gains of a real lamp, a
    30 ms latency with 5 ms jitter after show() returns; a rolling-shutter sensor with 25%
    corner vignetting, 1% PRNU and 4 e- DSNU; a turntable whose axis wobbles by 0.02 deg and
    runs out by 0.03 mm, with a 0.03 deg drive error once a turn; a board printed 0.3% large
    (measured by the user to 0.05 mm over its width) and bowed by 0.3 mm.
``harsh``
    Everything worse, as on a rig thrown together: stronger distortion outside the model,
    f/1.8 focused short of the axis, a visible coma, 2% leak and flare, 60 ms latency with 10 ms
    jitter, 40% vignetting, 2% PRNU, 12 e- DSNU, an axis wobbling 0.08 deg and running out
    0.15 mm, a 0.15 deg drive error, a board 1% large, measured to 0.2 mm and bowed 1 mm.

Figures measured on each are in ``benchmarks/realism.py`` and the README.
"""

from __future__ import annotations

import dataclasses

from sim.rig_config import SimRigConfig

#: Profile name -> the fields it changes from the defaults (ideal).
PROFILES: dict[str, dict] = {
    "ideal": {},
    "realistic": {
        "camera_dist": (-0.05, 0.03, 4e-4, -3e-4, -0.05),
        "camera_k4": 0.3, "camera_p3": 1.5, "camera_prism": (4e-4, 1e-3, -3e-4, -1e-3),
        "projector_k4": 0.1, "projector_p3": 1.0, "projector_prism": (3e-4, 5e-4, -2e-4, -5e-4),
        "camera_f_number": 2.8, "camera_focal_mm": 8.0,
        "camera_psf_asymmetry": 0.1, "camera_psf_tail_px": 1.5,
        "projector_f_number": 2.4, "projector_focal_mm": 15.0,
        "projector_psf_asymmetry": 0.05, "projector_psf_tail_px": 1.0,
        "projector_principal_y": 0.95, "projector_response": "srgb", "projector_gamma": 2.4,
        "projector_black_level": 0.01, "projector_flare": 0.005,
        "projector_channel_gain": (1.0, 0.95, 0.85), "projector_channel_gamma": (1.0, 1.02, 0.97),
        "projector_blocking": False, "projector_latency_s": 0.030, "projector_jitter_s": 0.005,
        "camera_vignetting": 0.25, "camera_prnu": 0.01, "camera_dsnu_e": 4.0, "camera_shutter": "rolling",
        "turntable_wobble_deg": 0.02, "turntable_runout_mm": 0.03, "turntable_step_error_deg": 0.03,
        "board_print_scale": 1.003, "board_bow_mm": 0.3, "board_measure_sigma_mm": 0.05,
    },
    "harsh": {
        "camera_dist": (-0.12, 0.08, 8e-4, -6e-4, -0.1),
        "camera_k4": 0.8, "camera_p3": 3.0, "camera_prism": (1e-3, 2.5e-3, -8e-4, -2.5e-3),
        "projector_k4": 0.3, "projector_p3": 2.5, "projector_prism": (8e-4, 1.2e-3, -5e-4, -1.2e-3),
        "camera_f_number": 1.8, "camera_focal_mm": 8.0, "camera_focus_m": 0.68,
        "camera_psf_asymmetry": 0.2, "camera_psf_tail_px": 2.0,
        "projector_f_number": 1.8, "projector_focal_mm": 15.0, "projector_focus_m": 0.72,
        "projector_psf_asymmetry": 0.15, "projector_psf_tail_px": 1.5,
        "projector_principal_y": 1.05, "projector_response": "srgb", "projector_gamma": 2.6,
        "projector_black_level": 0.02, "projector_flare": 0.02,
        "projector_channel_gain": (1.0, 0.85, 0.7), "projector_channel_gamma": (1.0, 1.05, 0.92),
        "projector_blocking": False, "projector_latency_s": 0.060, "projector_jitter_s": 0.010,
        "camera_vignetting": 0.4, "camera_prnu": 0.02, "camera_dsnu_e": 12.0, "camera_shutter": "rolling",
        "turntable_wobble_deg": 0.08, "turntable_runout_mm": 0.15, "turntable_step_error_deg": 0.15,
        "board_print_scale": 1.01, "board_bow_mm": 1.0, "board_measure_sigma_mm": 0.2,
    },
}


def profile_names() -> tuple[str, ...]:
    return tuple(PROFILES)


def profile_config(name: str, base: SimRigConfig | None = None) -> SimRigConfig:
    """The rig design of profile ``name`` (its values over ``base``, by default the defaults).

    Raises
    ------
    ValueError
        ``name`` is not a profile.
    """
    if name not in PROFILES:
        raise ValueError(f"unknown rig profile {name!r}; choose from {', '.join(PROFILES)}")
    return dataclasses.replace(base or SimRigConfig(), **PROFILES[name])
