"""The FabScan (FabScanPi HAT / FabScan shield) board: a turntable and two line lasers.

Protocol (FabScanPi firmware; commands end in LF). The firmware echoes every
character it receives, executes the line, prints any output and then a
``>`` prompt line:

=============================  ===============================================
``G02 T<steps> F<steps/s>``    blocking relative turntable move: the prompt
                               comes when the move has finished
``G01 T<steps> F<steps/s>``    non-blocking move: the prompt comes at once
``M17`` / ``M18``              motors on / off
``M21`` / ``M22``              laser 0 (right) on / off
``M19`` / ``M20``              laser 1 (left) on / off
``M200``                       firmware version line (``v.20190211``)
``M201``                       board number line (absent on old firmware)
=============================  ===============================================

**How the driver knows a move has finished.** Turntable moves use the blocking
``G02``: the firmware prints its prompt only after the last step. The driver
waits for it up to ``1.25 x`` the expected duration of the move (trapezoidal
profile from the feed and ``acceleration_steps_s2``, an estimate of the
firmware's fixed acceleration) plus ``stall_margin_s``; a later or missing
prompt is a stalled move: :class:`~drivers.errors.DeviceTimeoutError`.
``G01`` (:meth:`FabScanBoard.start_move_steps`) gives no completion signal at all.

Angles become whole steps (``steps_per_rev``, 3200 = a 200-step motor at 1/16
microstepping); the reported position is the step count, so it is quantised.
"""

from __future__ import annotations

import logging
import re

import serial

from drivers.errors import DeviceError, DeviceTimeoutError
from drivers.serial_boards.board import SerialBoard, move_duration_s
from drivers.serial_boards.port import SerialConnection, port_label

log = logging.getLogger(__name__)

PROMPT = ">"
_VERSION = re.compile(r"^v\.?\d{6,8}\b")
#: MOTHERBOARD numbers of the FabScanPi firmware's boards.h
BOARDS = {1: "FabScanPi HAT", 2: "Ciclop", 3: "Sanguinololu", 4: "CNC shield"}
_LASER_CODES = ((21, 22), (19, 20))   # (on, off) of laser 0 (right) and laser 1 (left)


class FabScanBoard(SerialBoard):
    """A board running the FabScanPi firmware.

    Parameters
    ----------
    port : str or serial.SerialBase
        Port path (``/dev/ttyAMA0`` on a FabScanPi HAT), pyserial URL
        (``sim-fabscan://name``) or an open pyserial object.
    baudrate : int
    timeout_s : float
        Time allowed for each reply.
    boot_s : float
        Time to let pass after opening the port before talking (an Arduino
        reboots when its port is opened; 0 for boards that do not).
    steps_per_rev : int
        Motor steps per turntable revolution.
    speed_steps_s : float
        Feed sent with every move.
    acceleration_steps_s2 : float
        The firmware's acceleration, for the expected move duration only.
    stall_margin_s : float
        Extra time a move may take beyond 1.25 x its expected duration.
    invert : bool
        Flip the motor's direction.
    name : str, optional
    """

    def __init__(self, port: str | serial.SerialBase, *, baudrate: int = 115200, timeout_s: float = 2.0,
                 boot_s: float = 2.0, steps_per_rev: int = 3200, speed_steps_s: float = 1000.0,
                 acceleration_steps_s2: float = 200.0, stall_margin_s: float = 2.0, invert: bool = False,
                 name: str | None = None) -> None:
        if int(steps_per_rev) < 1:
            raise ValueError(f"steps_per_rev must be a positive whole number, got {steps_per_rev}")
        for key, v in (("speed_steps_s", speed_steps_s), ("acceleration_steps_s2", acceleration_steps_s2)):
            if not v > 0:
                raise ValueError(f"{key} must be positive, got {v}")
        super().__init__(name or f"fabscan({port_label(port)})", laser_count=2)
        self._conn = SerialConnection(port, device="the FabScan board", baudrate=baudrate, timeout_s=timeout_s,
                                      line_ending="\n")
        self.boot_s = float(boot_s)
        self.steps_per_rev = int(steps_per_rev)
        self.speed_steps_s = float(speed_steps_s)
        self.acceleration_steps_s2 = float(acceleration_steps_s2)
        self.stall_margin_s = float(stall_margin_s)
        self._sign = -1 if invert else 1
        self._steps = 0
        self._position_lost = False
        self.firmware_version: str | None = None
        self.board_id: int | None = None

    @property
    def port(self) -> str:
        return self._conn.label

    # Connection.
    def _can_talk(self) -> bool:
        return self._conn.is_open and not self._conn.broken

    def _connect(self) -> None:
        self._conn.open()
        try:
            self._conn.wait(self.boot_s, doing="waiting for the board to boot")
            self._check_firmware()
            for _, off in _LASER_CODES:
                self._command(f"M{off}")
        except BaseException:
            self._conn.close()
            raise
        self._steps = 0
        self._position_lost = False
        log.info("connected to the FabScan board on %s (firmware %s, board %s)", self.port,
                 self.firmware_version, BOARDS.get(self.board_id, self.board_id))

    def _check_firmware(self) -> None:
        lines = self._command("M200")
        version = lines[0] if lines else ""
        if len(lines) != 1 or not _VERSION.match(version):
            raise DeviceError(
                f"the device on {self.port} answered the version query M200 with {lines!r}, not a FabScan "
                f"firmware version such as 'v.20190211': is this the FabScan board and its firmware? Choose "
                f"the right port or flash the FabScanPi firmware, then resume the session")
        self.firmware_version = version
        lines = self._command("M201")
        if not lines:
            log.warning("the FabScan firmware %s on %s does not report its board (M201); an update is "
                        "recommended", version, self.port)
            return
        try:
            self.board_id = int(lines[0])
        except ValueError:
            raise DeviceError(f"the device on {self.port} answered the board query M201 with {lines!r}, not a "
                              f"board number: is its firmware the FabScanPi firmware? Then resume the session"
                              ) from None

    def _disconnect(self) -> None:
        self._conn.close()
        log.info("disconnected from the FabScan board on %s", self.port)

    # Commands.
    def _command(self, text: str, *, timeout_s: float | None = None, stall: str | None = None) -> list[str]:
        """Send a line; returns the output lines between its echo and the prompt.

        With ``stall`` (a description of the move), a missing prompt is
        reported as a stalled move.
        """
        self._conn.discard_input()
        self._conn.send(text)
        echo = self._conn.read_line(waiting_for=f"the echo of {text!r}")
        if echo.strip() != text:
            raise DeviceError(f"the FabScan board on {self.port} echoed {echo!r} for {text!r}: a wrong baud rate "
                              f"({self._conn.baudrate}) or electrical noise? Check the cable and the baud rate, "
                              f"then resume the session")
        out: list[str] = []
        while True:
            try:
                line = self._conn.read_line(timeout_s=timeout_s, waiting_for=f"the prompt after {text!r}")
            except DeviceTimeoutError:
                if stall is None:
                    raise
                raise DeviceTimeoutError(
                    f"the turntable on {self.port} did not finish {stall} within {timeout_s:.1f} s: the motor "
                    f"stalled or the platform is blocked. Clear the platform, reset the board (close and reopen "
                    f"the turntable: an Arduino resets when its port opens; switch a FabScanPi HAT off and on), "
                    f"re-home it and resume the session") from None
            line = line.strip()
            if line == PROMPT:
                return out
            if line:
                out.append(line)

    # Turntable hooks.
    def _position_deg(self) -> float:
        return self._steps * 360.0 / self.steps_per_rev

    def _move_to(self, angle_deg: float) -> None:
        if self._position_lost:
            raise DeviceError(f"{self.name}: the position on {self.port} is unknown since a move stalled (the "
                              f"board may have finished it late); close and reopen the board, turn the platform "
                              f"back to its start mark, then resume")
        target = round(angle_deg * self.steps_per_rev / 360.0)
        delta = target - self._steps
        if delta == 0:
            return
        expected_s = move_duration_s(delta, self.speed_steps_s, self.acceleration_steps_s2)
        try:
            self._command(f"G02 T{self._sign * delta} F{self.speed_steps_s:g}", timeout_s=1.25 * expected_s +
                          self.stall_margin_s, stall=f"its move to {angle_deg:g} deg (expected {expected_s:.1f} s)")
        except DeviceTimeoutError:
            # Repeating the relative move could turn the platform twice: refuse further moves instead.
            self._position_lost = True
            raise
        self._steps = target

    def start_move_steps(self, steps: int) -> None:
        """Start a relative move of ``steps`` with ``G01`` and return at once.

        The firmware reports no end of a non-blocking move; the reported
        position assumes it completes. Prefer ``turntable.rotate_to``.
        """
        self._require_connected()
        if not self.turntable.motor_enabled:
            raise DeviceError(f"{self.name}: the motor is off; call turntable.set_motor(True) before moving")
        self._command(f"G01 T{self._sign * int(steps)} F{self.speed_steps_s:g}")
        self._steps += int(steps)

    def _set_zero(self) -> None:
        self._steps = 0     # the firmware counts nothing: zero is the driver's

    def _motor(self, enabled: bool) -> None:
        self._command("M17" if enabled else "M18")

    # Laser hook.
    def _laser(self, index: int, on: bool) -> None:
        on_code, off_code = _LASER_CODES[index]
        self._command(f"M{on_code if on else off_code}")
