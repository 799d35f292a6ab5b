"""The projector interface."""

from __future__ import annotations

import numpy as np

from drivers.device import Device


class Projector(Device):
    """A projector that shows one full-resolution image until told otherwise.

    Backends implement ``_resolution``, ``_show`` and optionally ``_blank``.
    ``show`` accepts uint8 images of shape ``(height, width)`` (grey) or
    ``(height, width, 3)`` (RGB); a wrong shape or dtype is a ``ValueError``.
    """

    def __init__(self, name: str | None = None) -> None:
        super().__init__(name)
        self._image: np.ndarray | None = None

    @property
    def resolution(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return self._resolution()

    @property
    def image(self) -> np.ndarray:
        """The image being shown (all zeros when blank)."""
        if self._image is None:
            w, h = self.resolution
            return np.zeros((h, w), np.uint8)
        return self._image

    def show(self, image: np.ndarray) -> None:
        """Show ``image``; returns once it is on the output."""
        self._require_open()
        image = np.asarray(image)
        w, h = self.resolution
        if image.shape[:2] != (h, w) or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
            raise ValueError(f"projector image must have shape ({h}, {w}) or ({h}, {w}, 3), "
                             f"got {image.shape}")
        if image.dtype != np.uint8:
            raise ValueError(f"projector image must be uint8, got {image.dtype}")
        self._show(image)
        self._image = image

    def blank(self) -> None:
        """Show black."""
        self._require_open()
        self._blank()
        self._image = None

    def _close(self) -> None:
        self._image = None

    # Hooks for backends.
    def _resolution(self) -> tuple[int, int]:
        raise NotImplementedError

    def _show(self, image: np.ndarray) -> None:
        raise NotImplementedError

    def _blank(self) -> None:
        w, h = self.resolution
        self._show(np.zeros((h, w), np.uint8))
