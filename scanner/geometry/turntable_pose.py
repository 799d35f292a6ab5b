"""The initial pose of a view from the turntable angle it was taken at (plans: :class:`scanner.methods.ScanPlan`)."""

from __future__ import annotations

import numpy as np

from calibration import frames


def turntable_from_camera(camera_from_base: np.ndarray, angle_deg: float) -> np.ndarray:
    """Pose of the camera in the turntable frame when the platform is at ``angle_deg``.

    ``base_from_turntable = rotation_z(angle)``, hence
    ``turntable_from_camera = rotation_z(-angle) @ base_from_camera``.
    """
    return frames.rotation_z(-angle_deg) @ frames.invert(camera_from_base)
