"""The FabScan (FabScanPi HAT / FabScan shield) board: a turntable and two line lasers.

Protocol (FabScanPi firmware; commands end in LF). The firmware echoes every
character it receives, executes the line, prints any output and then a
``>`` prompt. What the driver relies on comes from the firmware's sources and
the FabScanPi server that drives it (``docs/firmware.md`` cites the files):

=============================  ===============================================
``G02 T<n> F<f>``              turntable move of ``n`` steps; the prompt comes
                               when the move has ended (the firmware's own speed
                               and acceleration; ``F`` is not used)
``M17`` / ``M18``              motors on / off
``M21`` / ``M22``              laser 0 (right) on / off
``M19`` / ``M20``              laser 1 (left) on / off
``M200``                       firmware version line (``v.20190211``)
``M201``                       board number line (absent on older firmware)
=============================  ===============================================

Two generations of the firmware differ in ways that matter (told apart by the
date in the ``M200`` version):

* up to ``v.20170318``, the firmware multiplies ``T`` by 4 itself (``SCALER``,
  for the HAT's silent step sticks), turns both ways, and prints its prompt
  without a line end;
* later versions take ``T`` in motor steps (the FabScanPi server multiplies
  by 4, ``scaler``), print ``>`` on its own line, and **ignore moves with T <= 0**:
  the prompt comes at once and nothing turns.

So the driver never sends a backward move to a firmware that ignores them: the
turntable turns forward the rest of the way round instead (a turntable ends at
the same angle; always turning one way also takes up the gear's backlash the
same way every time). It sends LF only (newer firmware treats CR as a line end
too: ``CR LF`` would run each command and then an empty one).

**How the driver knows a move has finished**: the prompt after ``G02``. The
driver waits for it up to ``1.25 x`` the expected duration plus ``stall_margin_s``;
the expected duration uses ``speed_steps_s`` and ``acceleration_steps_s2``,
which default to the slowest speed and acceleration of the firmware versions
read (the firmware times moves itself and reports nothing), so no version's
move is mistaken for a stall. A missing prompt means the board stopped answering
(it hung or rebooted): :class:`~drivers.errors.DeviceTimeoutError`, and the position is
unknown until the board is reopened. The stepper is open-loop: a blocked
platform is invisible (the prompt comes as usual).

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

PROMPT = b">"
_VERSION = re.compile(r"^v\.?(\d{6,8})\b")
#: The last firmware version whose firmware multiplies T by 4 itself and turns backwards (configuration.h).
LAST_SCALING_VERSION = 20170318
#: MOTHERBOARD numbers of the FabScanPi firmware's boards.h
BOARDS = {1: "FabScanPi HAT", 2: "Ciclop", 3: "Sanguinololu", 4: "CNC shield"}
_LASER_CODES = ((21, 22), (19, 20))   # (on, off) of laser 0 (right) and laser 1 (left)
_MAX_T = 32767                        # the firmware reads T into a 16-bit int
_MAX_LINES = 16                       # output lines accepted before a prompt


def firmware_date(version: str) -> int:
    """The date in a FabScanPi version string (``v.20190211`` -> 20190211, ``v.160506`` -> 20160506)."""
    m = _VERSION.match(version)
    if m is None:
        raise ValueError(f"not a FabScanPi firmware version: {version!r}")
    digits = m.group(1)
    return int(digits) if len(digits) == 8 else 20000000 + int(digits[-6:])


class FabScanBoard(SerialBoard):
    """A board running the FabScanPi firmware.

    Parameters
    ----------
    port : str or serial.SerialBase
        Port path (``/dev/ttyAMA0`` on a FabScanPi HAT), pyserial URL
        (``sim-fabscan://name``) or an open pyserial object.
    baudrate : int
        115200 (firmware from 2017 on; older builds used 57600).
    timeout_s : float
        Time allowed for each reply.
    boot_s : float
        Time to let pass after opening the port before talking (an Arduino
        reboots when its port is opened; 0 for boards that do not).
    steps_per_rev : int
        Turntable steps per revolution, in the units of the FabScanPi server's ``turntable.steps``.
    scaler : int, optional
        Motor steps per step sent (``T`` is multiplied by it); None: 1 for firmware up to
        ``v.20170318`` (it multiplies by 4 itself), else 4, as the FabScanPi server does.
    speed_steps_s, acceleration_steps_s2 : float
        For the expected duration of a move, in steps of ``steps_per_rev``; the defaults are the
        slowest of the firmware versions read (75 steps/s = 300 motor steps/s, 125 steps/s^2).
    stall_margin_s : float
        Extra time a move may take beyond 1.25 x its expected duration.
    invert : bool
        Flip the motor's direction.
    name : str, optional
    """

    def __init__(self, port: str | serial.SerialBase, *, baudrate: int = 115200, timeout_s: float = 2.0,
                 boot_s: float = 2.0, steps_per_rev: int = 3200, scaler: int | None = None,
                 speed_steps_s: float = 75.0, acceleration_steps_s2: float = 125.0, stall_margin_s: float = 2.0,
                 invert: bool = False, name: str | None = None) -> None:
        if int(steps_per_rev) < 1 or (scaler is not None and int(scaler) < 1):
            raise ValueError(f"steps_per_rev and scaler must be positive whole numbers, got {steps_per_rev}, "
                             f"{scaler}")
        for key, v in (("speed_steps_s", speed_steps_s), ("acceleration_steps_s2", acceleration_steps_s2)):
            if not v > 0:
                raise ValueError(f"{key} must be positive, got {v}")
        super().__init__(name or f"fabscan({port_label(port)})", laser_count=2)
        self._conn = SerialConnection(port, device="the FabScan board", baudrate=baudrate, timeout_s=timeout_s,
                                      line_ending="\n")
        self.boot_s = float(boot_s)
        self.steps_per_rev = int(steps_per_rev)
        self._scaler_setting = None if scaler is None else int(scaler)
        self.scaler = self._scaler_setting or 1
        self.speed_steps_s = float(speed_steps_s)
        self.acceleration_steps_s2 = float(acceleration_steps_s2)
        self.stall_margin_s = float(stall_margin_s)
        self._sign = -1 if invert else 1
        self._steps = 0
        self._position_lost = False
        self.moves_backward = False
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
            self._clear_line()
            self._check_firmware()
            for _, off in _LASER_CODES:
                self._command(f"M{off}")
        except BaseException:
            self._conn.close()
            raise
        self._steps = 0
        self._position_lost = False
        log.info("connected to the FabScan board on %s (firmware %s, board %s; %d motor steps a step, %s)",
                 self.port, self.firmware_version, BOARDS.get(self.board_id, self.board_id), self.scaler,
                 "turns both ways" if self.moves_backward else "turns forward only")

    def _clear_line(self) -> None:
        """End whatever partial line the board holds (noise while it booted), as the FabScanPi server does."""
        self._conn.send_bytes(b"\n", doing="clearing the board's line")
        self._conn.wait(0.1, doing="clearing the board's line")
        self._conn.discard_input()

    def _check_firmware(self) -> None:
        lines = self._command("M200")
        version = lines[0] if lines else ""
        try:
            date = firmware_date(version)
        except ValueError:
            date = None
        if len(lines) != 1 or date is None:
            raise DeviceError(
                f"the device on {self.port} answered the version query M200 with {lines!r}, not a FabScan "
                f"firmware version such as 'v.20190211': is this the FabScan board and its firmware? Choose "
                f"the right port or flash the FabScanPi firmware, then resume the session")
        self.firmware_version = version
        old = date <= LAST_SCALING_VERSION
        self.moves_backward = old
        self.scaler = self._scaler_setting or (1 if old else 4)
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
        reported as a move that did not end.
        """
        self._conn.discard_input()
        self._conn.send(text)
        echo = ""
        for _ in range(3):               # a line end left over from the previous prompt may come first
            echo = self._conn.read_line(waiting_for=f"the echo of {text!r}").strip()
            if echo:
                break
        if echo != text:
            raise DeviceError(f"the FabScan board on {self.port} echoed {echo!r} for {text!r}: a wrong baud rate "
                              f"({self._conn.baudrate}) or electrical noise? Check the cable and the baud rate, "
                              f"then resume the session")
        out: list[str] = []
        for _ in range(_MAX_LINES):
            try:
                line = self._conn.read_line_or_prompt(PROMPT, timeout_s=timeout_s,
                                                      waiting_for=f"the prompt after {text!r}").strip()
            except DeviceTimeoutError:
                if stall is None:
                    raise
                raise DeviceTimeoutError(
                    f"the turntable on {self.port} did not finish {stall} within {timeout_s:.1f} s: the board "
                    f"stopped answering (it hung or rebooted). Reset the board (close and reopen the turntable: "
                    f"an Arduino resets when its port opens; switch a FabScanPi HAT off and on), turn the "
                    f"platform back to its start mark and resume the session") from None
            if line == PROMPT.decode():
                return out
            if not line.isprintable() or not line.isascii():
                raise DeviceError(f"garbled reply {line!r} from the FabScan board on {self.port} to {text!r}: a "
                                  f"wrong baud rate ({self._conn.baudrate}) or electrical noise? Check the cable "
                                  f"and the baud rate, then resume the session")
            if line:
                out.append(line)
        raise DeviceError(f"the FabScan board on {self.port} keeps sending lines in answer to {text!r} without "
                          f"its prompt: check the cable and the baud rate, then resume the session")

    # Turntable hooks.
    def _position_deg(self) -> float:
        if self._position_lost:
            raise DeviceError(f"{self.name}: the turntable's position on {self.port} is unknown since a move did "
                              f"not end; close and reopen the board, turn the platform back to its start mark, "
                              f"then resume")
        return self._steps * 360.0 / self.steps_per_rev

    def _move_to(self, angle_deg: float) -> None:
        if self._position_lost:
            self._position_deg()                       # raises, naming the way out
        target = round(angle_deg * self.steps_per_rev / 360.0)
        delta = target - self._steps
        if delta % self.steps_per_rev == 0 and (delta == 0 or not self.moves_backward):
            self._steps = target                       # already there (the same angle, a whole turn away)
            return
        motor = self._sign * delta
        if not self.moves_backward:
            motor %= self.steps_per_rev               # forward the rest of the way round
        expected_s = move_duration_s(motor, self.speed_steps_s, self.acceleration_steps_s2)
        budget_s = 1.25 * expected_s + self.stall_margin_s
        what = f"its move to {angle_deg:g} deg (expected {expected_s:.1f} s)"
        self._position_lost = True                     # until the prompt says the move has ended
        remaining = motor * self.scaler
        while remaining:
            chunk = max(-_MAX_T, min(_MAX_T, remaining))
            self._command(f"G02 T{chunk} F{round(self.speed_steps_s * self.scaler)}",
                          timeout_s=budget_s, stall=what)
            remaining -= chunk
        self._position_lost = False
        self._steps = target

    def _set_zero(self) -> None:
        self._steps = 0     # the firmware counts nothing: zero is the driver's

    def _motor(self, enabled: bool) -> None:
        self._command("M17" if enabled else "M18")

    # Laser hook.
    def _laser(self, index: int, on: bool) -> None:
        on_code, off_code = _LASER_CODES[index]
        self._command(f"M{on_code if on else off_code}")
