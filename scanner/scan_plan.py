"""Turntable scan plans and the initial view poses they imply."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration import frames


@dataclass(frozen=True)
class TurntablePlan:
    """Views at evenly spaced turntable angles over one revolution.

    Attributes
    ----------
    views : int
        Number of views (at least 3).
    start_deg : float
    """

    views: int = 16
    start_deg: float = 0.0

    def __post_init__(self) -> None:
        if not 3 <= self.views <= 720:
            raise ValueError(f"a turntable scan needs between 3 and 720 views, got {self.views}")

    @property
    def angles_deg(self) -> list[float]:
        return [self.start_deg + 360.0 * i / self.views for i in range(self.views)]


def turntable_from_camera(camera_from_base: np.ndarray, angle_deg: float) -> np.ndarray:
    """Pose of the camera in the turntable frame when the platform is at ``angle_deg``.

    ``base_from_turntable = rotation_z(angle)``, hence
    ``turntable_from_camera = rotation_z(-angle) @ base_from_camera``.
    """
    return frames.rotation_z(-angle_deg) @ frames.invert(camera_from_base)
