"""An emulated FabScan board running the FabScanPi firmware.

Written from the protocol description, not from the driver:

- Every byte received is echoed back. A CR or LF ends the line: the line is
  executed and a ``>`` prompt line follows (``>\\r\\n``). Words are a letter
  and a number, separated by spaces; unknown codes are ignored.
- ``G02 T<steps> F<steps/s>`` blocking relative move: the prompt comes when
  the move has ended. ``G01`` (also ``G00``, ``G04``) non-blocking: the prompt
  comes at once and the move runs on; a later move waits for it to finish.
- ``M17``/``M18`` motors on/off; ``M19``/``M20`` left laser (world laser 1)
  on/off; ``M21``/``M22`` right laser (world laser 0) on/off; ``M200`` version
  line; ``M201`` board number line.

Moves take the trapezoidal time of their step count at the feed (``F``;
``default_feed_steps_s`` when absent) and the firmware's fixed acceleration.
The firmware keeps no position; the platform angle changes when a move ends.
"""

from __future__ import annotations

import logging
import re

from sim.firmware.base import EmulatedFirmware
from sim.firmware.motion import Move

log = logging.getLogger(__name__)

VERSION = b"v.20190211"
FOREIGN_VERSION = b"Marlin 1.1.9"
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)")
_LASER_CODES = {19: (1, True), 20: (1, False), 21: (0, True), 22: (0, False)}


def _word(line: str, letter: str) -> float | None:
    """The number after ``letter`` at the start of the line or after a space, like the firmware's parser."""
    for token in line.split(" "):
        if token[:1] == letter:
            m = _NUMBER.match(token[1:])
            return float(m.group()) if m else 0.0
    return None


class FabScanFirmware(EmulatedFirmware):
    """The FabScanPi firmware.

    Parameters
    ----------
    steps_per_rev : int
        Motor steps per platform revolution (200-step motor at 1/16 microsteps).
    acceleration_steps_s2 : float
    default_feed_steps_s : float
    board : int
        What ``M201`` answers (1 = FabScanPi HAT).
    **kwargs
        ``clock``, ``platform``, ``faults`` of :class:`EmulatedFirmware`.
    """

    def __init__(self, *, steps_per_rev: int = 3200, acceleration_steps_s2: float = 200.0,
                 default_feed_steps_s: float = 1000.0, board: int = 1, **kwargs) -> None:
        super().__init__(**kwargs)
        self.steps_per_rev = int(steps_per_rev)
        self.acceleration_steps_s2 = float(acceleration_steps_s2)
        self.default_feed_steps_s = float(default_feed_steps_s)
        self.board = int(board)
        self.motor_enabled = False
        self._line = bytearray()
        self._busy_until_s = 0.0
        self._base_motor_deg = self.platform.motor_deg
        self._steps = 0                       # steps since power-up (internal only)
        self._pending: list[Move] = []

    def _receive(self, data: bytes) -> None:
        for byte in data:
            c = bytes([byte])
            if c in (b"\r", b"\n"):
                line = (bytes(self._line) + c).decode("ascii", errors="replace")
                self._line.clear()
                self._execute(line)
            else:
                self._line += c

    def _execute(self, raw: str) -> None:
        line = raw.strip("\r\n").strip().rstrip(";").strip()
        echo = raw.encode("ascii", errors="replace")
        log.debug("fabscan fw: %r", line)
        g, m = _word(line, "G"), _word(line, "M")
        out = b""
        prompt_at_s: float | None = None
        if g in (0, 1, 2, 4):
            steps = int(_word(line, "T") or 0)
            feed = _word(line, "F") or self.default_feed_steps_s
            end_s = self._queue_move(steps, feed)
            if g == 2 and end_s is not None:
                prompt_at_s = end_s
        if m is not None:
            m = int(m)
            if m in (17, 18):
                self.motor_enabled = m == 17
            elif m in _LASER_CODES:
                self.platform.set_laser(*_LASER_CODES[m])
            elif m == 200:
                out = (FOREIGN_VERSION if self.faults.wrong_banner else VERSION) + b"\r\n"
            elif m == 201:
                out = f"{self.board}\r\n".encode()
        if prompt_at_s is None:
            self._reply(echo + out + b">\r\n")
        else:
            self._reply(echo + out)
            if prompt_at_s != float("inf"):
                self._schedule(prompt_at_s, lambda: self._emit(b">\r\n"))

    def _queue_move(self, steps: int, feed: float) -> float | None:
        """Start (or queue) a move; returns when it ends (inf if it never does), None if empty."""
        if steps == 0:
            return None
        start_s = max(self.clock.now_s, self._busy_until_s)
        move = Move(start_s, self._steps, self._steps + steps, abs(feed), self.acceleration_steps_s2)
        self._steps += steps
        self.moves_started += 1
        fault = self.faults.move_fault(self.moves_started, self.commands_done)
        mid_s = start_s + 0.5 * move.duration_s
        if fault is None:
            self._busy_until_s = move.end_s
            self._pending.append(move)
            self._schedule(move.end_s, lambda: self._finish(move))
            return move.end_s
        self._busy_until_s = float("inf")
        self._schedule(mid_s, lambda: self._interrupt(move, mid_s, unplug=fault == "disconnect"))
        return float("inf")

    def _motor_deg(self, steps: float) -> float:
        return self._base_motor_deg + steps * 360.0 / self.steps_per_rev

    def _finish(self, move: Move) -> None:
        self._pending.remove(move)
        self.platform.stop_at(self._motor_deg(move.end))

    def _interrupt(self, move: Move, at_s: float, *, unplug: bool) -> None:
        self.platform.stop_at(self._motor_deg(round(move.position_at(at_s))))
        if unplug:
            self._unplug()
        else:
            log.info("fabscan fw: move of %d steps stalled", move.end - move.start)

    def close(self) -> None:
        """The port closed (the board will reboot): running moves still end."""
        for m in list(self._pending):
            self._finish(m)
        super().close()
