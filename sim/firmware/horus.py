"""An emulated Ciclop board running the Horus 0.2 firmware (GRBL 0.9 based).

Written from the protocol description (see the issue text and the public
firmware's behaviour), not from the driver:

- ``\\x18`` (soft reset, any time): stops any move, forgets the line being
  received and the feed rate, answers ``\\r\\nHorus 0.2 ['$' for help]\\r\\n``.
  A reset during a move leaves the board in alarm (``['$H'|'$X' to unlock]``,
  status ``Alarm``, G-code answered ``error: Alarm lock``) until ``$X``.
- ``?`` (real time, any time, no line ending): ``<Idle,MPos:..,WPos:..>`` or
  ``<Run,...>`` with the position in degrees (3 decimals).
- Lines end at CR or LF (an empty line is ignored); letters may be lower case
  and spaced. ``G1F<deg/s>`` feed, ``G1X<deg>`` absolute move (needs a feed;
  ``ok`` as soon as the move is queued, like GRBL's planner), ``G50`` current
  position becomes zero, ``M17``/``M18`` motor on/off, ``M71T<n>``/``M70T<n>``
  laser n (1..2) on/off, ``M50T<pin>`` light sensor (a number line then
  ``ok``), ``$120=<deg/s^2>`` acceleration, ``$`` help, ``$$`` settings.
  Everything else: ``error: ...`` lines as GRBL prints them.

Moves are quantised to motor steps (``steps_per_deg``), queued one after the
other, and take the trapezoidal time of their distance at the feed and
acceleration; the platform (and world) angle changes when a move ends.
"""

from __future__ import annotations

import logging
import re

from sim.firmware.base import EmulatedFirmware
from sim.firmware.motion import Move

log = logging.getLogger(__name__)

HORUS_BANNER = b"\r\nHorus 0.2 ['$' for help]\r\n"
FOREIGN_BANNER = b"\r\nGrbl 0.9j ['$' for help]\r\n"
_WORD = re.compile(r"([A-Z])([-+]?(?:\d+\.?\d*|\.\d+))")
_HELP = (b"$$ (view settings)\r\n$# (view # parameters)\r\n$G (view parser state)\r\n$I (view build info)\r\n"
         b"$N (view startup blocks)\r\n$x=value (save setting)\r\n$Nx=line (save startup block)\r\n"
         b"$C (check gcode mode)\r\n$X (kill alarm lock)\r\n~ (cycle start)\r\n! (feed hold)\r\n"
         b"? (current status)\r\nctrl-x (reset)\r\n")


def _err(text: str) -> bytes:
    return f"error: {text}\r\n".encode()


class HorusFirmware(EmulatedFirmware):
    """The Horus 0.2 firmware of a Ciclop board.

    Parameters
    ----------
    steps_per_deg : float
        Motor steps per degree of the platform (3200 steps per turn).
    acceleration_deg_s2 : float
        Acceleration until ``$120`` changes it (kept across soft resets, as
        GRBL keeps its settings in EEPROM).
    ldr_dark, ldr_per_laser : int
        Light sensor reading with the lasers off, and what each laser adds.
    **kwargs
        ``clock``, ``platform``, ``faults`` of :class:`EmulatedFirmware`.
    """

    def __init__(self, *, steps_per_deg: float = 3200 / 360, acceleration_deg_s2: float = 200.0,
                 ldr_dark: int = 60, ldr_per_laser: int = 350, **kwargs) -> None:
        super().__init__(**kwargs)
        self.steps_per_deg = float(steps_per_deg)
        self.acceleration_deg_s2 = float(acceleration_deg_s2)
        self.max_rate_deg_s = 5000.0
        self.ldr_dark, self.ldr_per_laser = int(ldr_dark), int(ldr_per_laser)
        self.motor_enabled = False
        self.alarm = False
        self._line = bytearray()
        self._zero_motor_deg = self.platform.motor_deg     # motor angle where the position counter is 0
        self._counter_deg = 0.0                             # machine position after the last finished move
        self._boot()

    def _boot(self) -> None:
        """Power-up / soft-reset state; settings and the machine position survive a soft reset."""
        self.feed_deg_s = 0.0
        self._moves: list[Move] = []
        self._stalled: Move | None = None
        self._stall_deg = 0.0

    # Position bookkeeping: the counter is the commanded position in machine degrees.
    def _queue_end_deg(self) -> float:
        return self._moves[-1].end if self._moves else self._counter_deg

    def _running(self) -> Move | None:
        if self._stalled is not None:
            return self._stalled
        now = self.clock.now_s
        for m in self._moves:
            if m.start_s <= now < m.end_s:
                return m
        return None

    def _position_now_deg(self) -> float:
        m = self._running()
        if m is None:
            return self._counter_deg
        pos = m.position_at(self.clock.now_s) if m is not self._stalled else self._stall_deg
        return round(pos * self.steps_per_deg) / self.steps_per_deg

    # Input.
    def _receive(self, data: bytes) -> None:
        for byte in data:
            c = bytes([byte])
            if c == b"\x18":
                self._soft_reset()
            elif c == b"?":
                self._status_report()
            elif c in (b"\r", b"\n"):
                line, self._line = bytes(self._line), bytearray()
                self._execute(line.decode("ascii", errors="replace"))
            elif byte > 0x20:
                self._line += c.upper()

    def _soft_reset(self) -> None:
        now = self.clock.now_s
        m = self._running()
        self.alarm = m is not None              # GRBL: a reset during a move locks the board until $X
        if m is not None:                       # the motor stops where it is
            stop = self._stall_deg if m is self._stalled else m.position_at(now)
            stop = round(stop * self.steps_per_deg) / self.steps_per_deg
            self.platform.stop_at(self._zero_motor_deg + stop)
            self._counter_deg = stop
        self._cancel_events()
        self._line.clear()
        self._boot()
        self._reply(FOREIGN_BANNER if self.faults.wrong_banner else HORUS_BANNER)
        if self.alarm:
            self._emit(b"['$H'|'$X' to unlock]\r\n")

    def _status_report(self) -> None:
        state = "Alarm" if self.alarm else "Run" if self._running() is not None else "Idle"
        p = self._position_now_deg()
        self._emit(f"<{state},MPos:{p:.3f},0.000,0.000,WPos:{p:.3f},0.000,0.000>\r\n".encode())

    # Lines.
    def _execute(self, line: str) -> None:
        if not line:
            return
        log.debug("horus fw: %r", line)
        if line.startswith("$"):
            self._reply(self._system(line))
            return
        if self.alarm:
            self._reply(_err("Alarm lock"))
            return
        words = _WORD.findall(line)
        if "".join(a + b for a, b in words) != line:
            self._reply(_err("Bad number format" if line[:1].isalpha() else "Expected command letter"))
            return
        self._reply(self._gcode(words))

    def _system(self, line: str) -> bytes:
        if line == "$":
            return _HELP + b"ok\r\n"
        if line == "$X":
            unlocked, self.alarm = self.alarm, False
            return (b"[Caution: Unlocked]\r\n" if unlocked else b"") + b"ok\r\n"
        if line == "$$":
            return (f"$110={self.max_rate_deg_s:.3f} (x max rate, deg/sec)\r\n"
                    f"$120={self.acceleration_deg_s2:.3f} (x accel, deg/sec^2)\r\nok\r\n").encode()
        m = re.fullmatch(r"\$(\d+)=([-+]?\d*\.?\d+)", line)
        if m is None:
            return _err("Invalid statement")
        value = float(m.group(2))
        if value < 0:
            return _err("Value < 0")
        if m.group(1) == "120":
            self.acceleration_deg_s2 = value
        elif m.group(1) == "110":
            self.max_rate_deg_s = value
        return b"ok\r\n"

    def _gcode(self, words: list[tuple[str, str]]) -> bytes:
        g = m = None
        values: dict[str, float] = {}
        for letter, number in words:
            v = float(number)
            if letter == "G":
                if v not in (1, 50):
                    return _err("Unsupported command")
                g = int(v)
            elif letter == "M":
                if v not in (17, 18, 50, 70, 71):
                    return _err("Unsupported command")
                m = int(v)
            elif letter in "FTX":
                if letter in values:
                    return _err("Invalid gcode ID:25")          # word repeated
                if letter in "FT" and v < 0:
                    return _err("Value < 0")
                values[letter] = v
            else:
                return _err("Unsupported command")
        if "F" in values:
            self.feed_deg_s = min(values["F"], self.max_rate_deg_s)
        if g == 50:
            self._set_zero()
        if "X" in values:
            if self.feed_deg_s <= 0:
                return _err("Undefined feed rate")
            self._queue_move(values["X"])
        if m in (17, 18):
            self.motor_enabled = m == 17
        elif m in (70, 71):
            t = int(values.get("T", 0))
            if 1 <= t <= 2:
                self.platform.set_laser(t - 1, m == 71)
        elif m == 50:
            lit = sum(bool(x) for x in self.platform.lasers_on)
            return f"{self.ldr_dark + self.ldr_per_laser * lit}\r\nok\r\n".encode()
        return b"ok\r\n"

    def _set_zero(self) -> None:
        p = self._position_now_deg()
        self._zero_motor_deg += p
        self._counter_deg = 0.0
        self._moves = [Move(m.start_s, m.start - p, m.end - p, m.speed, m.acceleration) for m in self._moves]

    def _queue_move(self, x_deg: float) -> None:
        target = round(x_deg * self.steps_per_deg) / self.steps_per_deg
        start_pos = self._queue_end_deg()
        start_s = max(self.clock.now_s, self._moves[-1].end_s if self._moves else 0.0)
        move = Move(start_s, start_pos, target, self.feed_deg_s, self.acceleration_deg_s2)
        if move.distance == 0.0:
            return
        if self._stalled is not None:           # the planner is stuck behind the stalled move
            self._moves.append(move)
            return
        self.moves_started += 1
        self._moves.append(move)
        fault = self.faults.move_fault(self.moves_started, self.commands_done)
        mid_s = move.start_s + 0.5 * move.duration_s
        if fault == "disconnect":
            self._schedule(mid_s, lambda: self._interrupt(move, mid_s, unplug=True))
        elif fault == "stall":
            self._schedule(mid_s, lambda: self._interrupt(move, mid_s, unplug=False))
        else:
            self._schedule(move.end_s, lambda: self._finish(move))

    def _finish(self, move: Move) -> None:
        self._moves.remove(move)
        self._counter_deg = move.end
        self.platform.stop_at(self._zero_motor_deg + move.end)

    def _interrupt(self, move: Move, at_s: float, *, unplug: bool) -> None:
        stop = move.position_at(at_s)
        self.platform.stop_at(self._zero_motor_deg + stop)
        if unplug:
            self._moves.clear()
            self._unplug()
            return
        log.info("horus fw: move to %.3f deg stalled at %.3f deg", move.end, stop)
        self._stalled, self._stall_deg = move, stop
        self._moves = [move]

    def close(self) -> None:
        """The port closed: queued moves still run to their end (the board is not reset)."""
        for m in list(self._moves):
            if m is not self._stalled:
                self._finish(m)
        super().close()
