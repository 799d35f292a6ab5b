"""The sRGB transfer curve (IEC 61966-2-1): what 8-bit colours in mesh files and on screens mean.

Mesh colours are stored sRGB-encoded (PLY, OBJ and viewers show them as they
are); glTF's ``COLOR_0``, the fusion's colour channel and reflectance are linear.
"""

from __future__ import annotations

import numpy as np


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] to linear."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear values (clipped to [0, 1]) to sRGB encoding in [0, 1]."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def linear_to_srgb8(c: np.ndarray) -> np.ndarray:
    """Linear values to 8-bit sRGB (uint8); NaN becomes 0."""
    return np.rint(linear_to_srgb(np.nan_to_num(c)) * 255.0).astype(np.uint8)


def srgb8_to_linear(c: np.ndarray) -> np.ndarray:
    """8-bit sRGB (uint8) to linear values in [0, 1]."""
    return srgb_to_linear(np.asarray(c, dtype=np.float64) / 255.0)
