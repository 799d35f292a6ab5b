"""The camera interface."""

from __future__ import annotations

import logging

from drivers.device import Device
from drivers.frame import Frame

log = logging.getLogger(__name__)


class Camera(Device):
    """A camera that captures single frames on request.

    Backends implement ``_capture``, ``_resolution`` and the ``_set_*`` hooks,
    and set the ranges ``exposure_range_s`` and ``gain_range``.
    Errors: :class:`~drivers.errors.DeviceNotOpenError` outside the device's
    lifetime, ``ValueError`` for settings out of range,
    :class:`~drivers.errors.DeviceTimeoutError` when no frame arrives in time,
    :class:`~drivers.errors.DeviceError` for any other device failure.
    """

    exposure_range_s: tuple[float, float] = (1e-5, 10.0)
    gain_range: tuple[float, float] = (1.0, 64.0)

    def __init__(self, name: str | None = None, *, exposure_s: float = 0.02, gain: float = 1.0) -> None:
        super().__init__(name)
        self._exposure_s = self._check_range("exposure_s", exposure_s, self.exposure_range_s)
        self._gain = self._check_range("gain", gain, self.gain_range)

    @staticmethod
    def _check_range(what: str, value: float, bounds: tuple[float, float]) -> float:
        value = float(value)
        if not bounds[0] <= value <= bounds[1]:
            raise ValueError(f"{what}={value:g} is outside the camera's range "
                             f"[{bounds[0]:g}, {bounds[1]:g}]")
        return value

    @property
    def resolution(self) -> tuple[int, int]:
        """``(width, height)`` in pixels; images are arrays of shape ``(height, width)``."""
        return self._resolution()

    @property
    def exposure_s(self) -> float:
        return self._exposure_s

    @exposure_s.setter
    def exposure_s(self, value: float) -> None:
        value = self._check_range("exposure_s", value, self.exposure_range_s)
        if self.is_open:
            self._set_exposure(value)
        self._exposure_s = value

    @property
    def gain(self) -> float:
        return self._gain

    @gain.setter
    def gain(self, value: float) -> None:
        value = self._check_range("gain", value, self.gain_range)
        if self.is_open:
            self._set_gain(value)
        self._gain = value

    def capture(self, *, timeout_s: float = 5.0) -> Frame:
        """Take one frame, exposed after this call started."""
        self._require_open()
        if timeout_s <= 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        return self._capture(timeout_s)

    # Hooks for backends.
    def _open(self) -> None:
        self._set_exposure(self._exposure_s)
        self._set_gain(self._gain)

    def _resolution(self) -> tuple[int, int]:
        raise NotImplementedError

    def _set_exposure(self, exposure_s: float) -> None:
        """Apply an exposure already checked against ``exposure_range_s``."""

    def _set_gain(self, gain: float) -> None:
        """Apply a gain already checked against ``gain_range``."""

    def _capture(self, timeout_s: float) -> Frame:
        raise NotImplementedError
