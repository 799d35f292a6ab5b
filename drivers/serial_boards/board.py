"""A controller board on one serial line that is both a turntable and a set of line lasers.

The Ciclop (Horus firmware) and FabScan boards drive the turntable's stepper
and the lasers over a single connection. :class:`SerialBoard` owns that
connection and counts its users: the board itself and its two views,
:class:`BoardTurntable` (a :class:`~drivers.turntable.Turntable`) and
:class:`BoardLaser` (a :class:`~drivers.laser.LineLaser`). Each view is a
complete device for a :class:`~drivers.rig.Rig`: opening the first of them
connects to the board, closing the last one disconnects, so
``Rig(camera=..., turntable=board.turntable, laser=board.laser)`` just works.

Subclasses implement the protocol hooks (``_connect``, ``_disconnect``,
``_move_to``, ``_set_zero``, ``_motor``, ``_laser``).
"""

from __future__ import annotations

import logging
import math

from drivers.device import Device
from drivers.errors import DeviceNotOpenError
from drivers.laser import LineLaser
from drivers.turntable import Turntable

log = logging.getLogger(__name__)


def move_duration_s(distance: float, speed: float, acceleration: float) -> float:
    """Time of a trapezoidal (or triangular) move from rest to rest.

    ``distance`` in any unit, ``speed`` in units/s, ``acceleration`` in units/s^2.
    """
    d = abs(float(distance))
    if d == 0.0:
        return 0.0
    if not speed > 0 or not acceleration > 0:
        raise ValueError(f"speed and acceleration must be positive, got {speed}, {acceleration}")
    if d >= speed * speed / acceleration:        # reaches cruise speed
        return d / speed + speed / acceleration
    return 2.0 * math.sqrt(d / acceleration)      # accelerates half way, then brakes


class SerialBoard(Device):
    """A board on one serial connection, shared by its turntable and laser views.

    Parameters
    ----------
    name : str
    laser_count : int
        Number of lasers of the :attr:`laser` view.
    """

    def __init__(self, name: str, *, laser_count: int) -> None:
        super().__init__(name)
        self._users = 0
        self.turntable = BoardTurntable(self, name=f"{name}.turntable")
        self.laser = BoardLaser(self, name=f"{name}.laser", count=laser_count)

    def _acquire(self) -> None:
        if self._users == 0:
            self._connect()
        self._users += 1

    def _release(self) -> None:
        self._users -= 1
        if self._users == 0:
            self._disconnect()

    def _open(self) -> None:
        self._acquire()

    def _close(self) -> None:
        self._release()

    @property
    def is_connected(self) -> bool:
        """Whether the board, or one of its views, is open."""
        return self._users > 0

    def _require_connected(self) -> None:
        if self._users == 0:
            raise DeviceNotOpenError(f"{self.name} is not open: open the board or one of its views "
                                     f"(turntable, laser) first, e.g. 'with board:'")

    # Protocol hooks.
    def _can_talk(self) -> bool:
        """Whether the connection still works (closing skips switching things off when not)."""
        return True

    def _connect(self) -> None:
        raise NotImplementedError

    def _disconnect(self) -> None:
        raise NotImplementedError

    def _position_deg(self) -> float:
        raise NotImplementedError

    def _move_to(self, angle_deg: float) -> None:
        raise NotImplementedError

    def _set_zero(self) -> None:
        raise NotImplementedError

    def _motor(self, enabled: bool) -> None:
        raise NotImplementedError

    def _laser(self, index: int, on: bool) -> None:
        raise NotImplementedError


class _BoardView:
    """What a board's turntable and lasers share: opening one connects to the board (reference counted);
    closing it switches its device off if the board still answers, else only forgets the state."""

    board: SerialBoard

    def _open(self) -> None:
        self.board._acquire()

    def _close(self) -> None:
        try:
            if self.board._can_talk():
                super()._close()
            else:
                self._forget()
        finally:
            self.board._release()

    def _forget(self) -> None:
        raise NotImplementedError


class BoardTurntable(_BoardView, Turntable):
    """The turntable of a :class:`SerialBoard`; opening it connects to the board."""

    def __init__(self, board: SerialBoard, *, name: str) -> None:
        super().__init__(name)
        self.board = board

    def _forget(self) -> None:
        self._motor_on = False

    def _position_deg(self) -> float:
        return self.board._position_deg()

    def _rotate_to(self, angle_deg: float) -> None:
        self.board._move_to(angle_deg)

    def _home(self) -> None:
        self.board._set_zero()

    def _set_motor(self, enabled: bool) -> None:
        self.board._motor(enabled)


class BoardLaser(_BoardView, LineLaser):
    """The line lasers of a :class:`SerialBoard`; opening them connects to the board."""

    def __init__(self, board: SerialBoard, *, name: str, count: int) -> None:
        super().__init__(name, count=count)
        self.board = board

    def _forget(self) -> None:
        self._on = [False] * self.count

    def _set_laser(self, index: int, on: bool) -> None:
        self.board._laser(index, on)
