"""A captured camera frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Frame:
    """One image from a camera.

    Attributes
    ----------
    image : (H, W) or (H, W, 3) array
        uint8 or uint16 pixel values as the sensor delivered them.
    timestamp_s : float
        When exposure started, in seconds on the camera's clock (monotonic).
    sequence : int
        The camera's frame counter; consecutive captures differ by one unless
        frames were dropped.
    exposure_s, gain : float
        The settings the frame was taken with.
    """

    image: np.ndarray
    timestamp_s: float
    sequence: int
    exposure_s: float
    gain: float
