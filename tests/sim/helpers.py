"""Helpers for the simulator tests (imported by module name; this directory is on sys.path)."""

from __future__ import annotations

import numpy as np

WHITE = np.full((768, 1024), 255, np.uint8)
BLACK = np.zeros((768, 1024), np.uint8)


def capture(rig, pattern):
    rig.projector.show(pattern)
    return rig.camera.capture()


def linear(image: np.ndarray, rig) -> np.ndarray:
    """Undo the simulated camera's gamma encoding: linear signal in [0, 1]."""
    gamma = rig.ground_truth._world.config.gamma
    return (image.astype(np.float64) / 255.0) ** (1.0 / gamma)
