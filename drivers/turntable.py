"""The turntable interface."""

from __future__ import annotations

import logging
import math

from drivers.device import Device
from drivers.errors import DeviceError

log = logging.getLogger(__name__)


class Turntable(Device):
    """A rotary stage. Angles are degrees, positive counter-clockwise seen from above.

    ``position_deg`` is what the device reports (its step count), which can
    differ from the true angle by backlash and missed steps; reconstruction
    treats it as an initial estimate. Moves block until finished. Moving with
    the motor off is a :class:`~drivers.errors.DeviceError`.
    """

    def __init__(self, name: str | None = None) -> None:
        super().__init__(name)
        self._motor_on = False

    @property
    def position_deg(self) -> float:
        self._require_open()
        return self._position_deg()

    @property
    def motor_enabled(self) -> bool:
        return self._motor_on

    def set_motor(self, enabled: bool) -> None:
        """Energise (``True``) or release (``False``) the motor."""
        self._require_open()
        self._set_motor(bool(enabled))
        self._motor_on = bool(enabled)

    def home(self) -> None:
        """Declare the current position to be zero."""
        self._require_open()
        self._home()

    def rotate_to(self, angle_deg: float) -> None:
        """Move to the absolute reported angle ``angle_deg``."""
        self._check_move(angle_deg)
        log.debug("%s: rotate to %.3f deg", self.name, angle_deg)
        self._rotate_to(float(angle_deg))

    def rotate_by(self, delta_deg: float) -> None:
        """Move by ``delta_deg`` relative to the reported position."""
        self._check_move(delta_deg)
        self._rotate_to(self._position_deg() + float(delta_deg))

    def _check_move(self, angle: float) -> None:
        self._require_open()
        if not math.isfinite(angle):
            raise ValueError(f"turntable angle must be finite, got {angle}")
        if not self._motor_on:
            raise DeviceError(f"{self.name}: the motor is off; call set_motor(True) before moving")

    def _close(self) -> None:
        if self._motor_on:
            try:
                self._set_motor(False)
            finally:
                self._motor_on = False

    # Hooks for backends.
    def _position_deg(self) -> float:
        raise NotImplementedError

    def _rotate_to(self, angle_deg: float) -> None:
        raise NotImplementedError

    def _home(self) -> None:
        raise NotImplementedError

    def _set_motor(self, enabled: bool) -> None:
        raise NotImplementedError
