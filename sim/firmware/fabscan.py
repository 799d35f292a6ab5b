"""An emulated FabScan board running the FabScanPi firmware, as its sources behave, in two generations.

Written from the firmware's sources (FabScanPi-Firmware; ``docs/firmware.md`` cites the files):

- Power-up (an Arduino reboots when its port opens): bytes received during the
  bootloader's ``boot_s`` are lost; the firmware prints nothing until asked.
- Every character received is echoed at once. A line ends at LF (and, in the
  newer generation, also at CR: ``M200\\r\\n`` runs the line and then an empty
  one, two prompts; the older one drops CR without echoing it). At most 63
  characters are kept (the rest is echoed and dropped). After a line: its
  output, then the prompt, ``>`` (older: no line end; newer: ``>\\r\\n``).
- Numbers are read with ``atoi`` after the letter at the start of the line or
  after a space, into a 16-bit ``int``. One G and one M command per line;
  unknown codes are ignored.
- ``G02 T<n>`` turns the turntable and answers only once the move has ended
  (AccelStepper ``runToNewPosition``: a trapezoid at the firmware's own maximum
  speed and acceleration; the ``F`` word is not used). ``G00``/``G01``/``G04``
  also block, at constant speed: 100 steps/s in the older generation, the ``F``
  word in the newer (``F0`` never ends: the board hangs).
- The older generation (``v.20170318``: ``SCALER 4``) multiplies ``T`` by 4
  itself and turns both ways; the newer (``v.20190211``) takes ``T`` in motor
  steps (the FabScanPi server multiplies by 4) and **ignores moves with T <= 0**:
  it answers the prompt at once and nothing turns.
- ``M17``/``M18`` motor on/off; ``M19``/``M20`` left laser (world laser 1);
  ``M21``/``M22`` right laser (world laser 0); ``M200`` version line; ``M201``
  board number line (newer generation only).

The firmware keeps no position; the platform angle changes when a move ends.
The stepper is open-loop: a ``stall`` fault makes the platform lag while the
firmware answers as usual.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from sim.firmware.base import EmulatedFirmware
from sim.firmware.faults import FaultPlan
from sim.firmware.motion import Move

log = logging.getLogger(__name__)

FOREIGN_VERSION = b"Marlin 1.1.9"
MAX_BUF = 64
MOTOR_STEPS_PER_REV = 12800      # 3200 steps (200-step motor, 1/16) x 4, the scaler the FabScanPi HAT needs
_LASER_CODES = {19: (1, True), 20: (1, False), 21: (0, True), 22: (0, False)}


@dataclass(frozen=True)
class Generation:
    """What one generation of the FabScanPi firmware does (see the module docstring)."""

    version: str
    board_query: bool              # answers M201
    prompt: bytes
    cr_ends_line: bool             # CR is echoed and ends a line (else dropped)
    scaler: int                    # the firmware multiplies T by this
    moves_backward: bool
    max_speed: float               # G02: AccelStepper maxSpeed, motor steps/s
    acceleration: float            # G02: motor steps/s^2
    constant_speed: float | None   # G00/G01/G04, motor steps/s; None: the F word


GENERATIONS = {
    "v.20170318": Generation("v.20170318", board_query=False, prompt=b">", cr_ends_line=False, scaler=4,
                             moves_backward=True, max_speed=2000.0, acceleration=500.0, constant_speed=100.0),
    "v.20190211": Generation("v.20190211", board_query=True, prompt=b">\r\n", cr_ends_line=True, scaler=1,
                             moves_backward=False, max_speed=2000.0, acceleration=500.0, constant_speed=None),
}
DEFAULT_VERSION = "v.20190211"


def atoi(text: str) -> int:
    """C's ``atoi`` into an AVR ``int`` (16 bits, wrapping)."""
    text = text.lstrip(" \t")
    sign, i = 1, 0
    if text[:1] in "+-" and text[:1]:
        sign, i = (-1 if text[0] == "-" else 1), 1
    j = i
    while j < len(text) and text[j].isdigit():
        j += 1
    value = sign * int(text[i:j]) if j > i else 0
    return (value + 0x8000) % 0x10000 - 0x8000


def parse_number(line: str, letter: str, default: int) -> int:
    """The firmware's parsenumber: the letter at the start of the line or after a space."""
    for token in line.split(" "):
        if token[:1] == letter:
            return atoi(token[1:])
    return default


class FabScanFirmware(EmulatedFirmware):
    """The FabScanPi firmware.

    Parameters
    ----------
    version : str
        A key of :data:`GENERATIONS`.
    board : int
        What ``M201`` answers (1 = FabScanPi HAT).
    boot_s : float
        Time from power-up (opening the port) until the firmware listens.
    **kwargs
        ``clock``, ``platform``, ``faults`` of :class:`EmulatedFirmware`.
    """

    def __init__(self, *, version: str = DEFAULT_VERSION, board: int = 1, boot_s: float = 1.0, **kwargs) -> None:
        super().__init__(**kwargs)
        if version not in GENERATIONS:
            raise ValueError(f"unknown FabScan firmware {version!r}; emulated: {', '.join(GENERATIONS)}")
        self.gen = GENERATIONS[version]
        self.board = int(board)
        self._power_up(boot_s)

    def _power_up(self, boot_s: float) -> None:
        self.motor_enabled = False
        self._line = bytearray()
        self._base_motor_deg = self.platform.motor_deg
        self._steps = 0.0                    # motor steps since power-up (the firmware itself counts nothing)
        self._slip = 0.0                     # steps the motor lost (stalls)
        self._move: Move | None = None
        self._deaf_until_s = self.clock.now_s + boot_s
        for i in range(len(self.platform.lasers_on)):
            self.platform.set_laser(i, False)

    @property
    def version_line(self) -> bytes:
        return FOREIGN_VERSION if self.faults.wrong_banner else self.gen.version.encode()

    def _receive(self, data: bytes) -> None:
        for byte in data:
            if self.clock.now_s < self._deaf_until_s:
                continue
            if self._move is not None:       # blocked in a move loop: the byte waits in the serial buffer
                self._backlog += bytes([byte])
                continue
            self._char(bytes([byte]))

    _backlog = b""

    def _char(self, c: bytes) -> None:
        if c == b"\r" and not self.gen.cr_ends_line:
            return
        self._emit(c)                                   # echoed as it arrives
        if len(self._line) < MAX_BUF - 1:
            self._line += c
        if c == b"\n" or c == b"\r":
            line = bytes(self._line).decode("ascii", errors="replace")
            self._line.clear()
            self._execute(line)

    def _execute(self, raw: str) -> None:
        line = raw.rstrip("\r\n")
        log.debug("fabscan fw: %r", line)
        out = b""
        blocking_s: float | None = None
        g = parse_number(line, "G", -1) if not line.startswith(";") else -1
        m = parse_number(line, "M", -1) if not line.startswith(";") else -1
        if g in (0, 1, 2, 4):
            blocking_s = self._start_move(parse_number(line, "T", 0), parse_number(line, "F", 0), blocking=g == 2)
        if m in (17, 18):
            self.motor_enabled = m == 17
        elif m in _LASER_CODES:
            self.platform.set_laser(*_LASER_CODES[m])
        elif m == 200:
            out = self.version_line + b"\r\n"
        elif m == 201 and self.gen.board_query:
            out = f"{self.board}\r\n".encode()
        if blocking_s is None:
            self._reply(out + self.gen.prompt)
        elif blocking_s == float("inf"):
            log.info("fabscan fw: a move at speed 0: the board hangs")
            self.hung = True
        else:
            self._move_end_reply = out + self.gen.prompt
            self._schedule(blocking_s, self._move_done)

    def _start_move(self, t: int, feed: int, *, blocking: bool) -> float | None:
        """Start a move of ``T`` = ``t``; returns when its loop ends (the prompt), or None for no move."""
        gen = self.gen
        if t == 0 or (t < 0 and not gen.moves_backward):
            return None
        steps = t * gen.scaler
        if blocking:
            speed, accel = gen.max_speed, gen.acceleration
        else:
            speed = gen.constant_speed if gen.constant_speed is not None else float(abs(feed))
            if speed <= 0:
                return float("inf")
            accel = 1e9                                 # runSpeedToPosition: no acceleration
        move = Move(self.clock.now_s, self._steps, self._steps + steps, speed, accel)
        self._move = move
        self.moves_started += 1
        fault = self.faults.move_fault(self.moves_started, self.commands_done)
        if fault is not None:
            at = move.start_s + fault.at * move.duration_s
            self._schedule(at, lambda: self._strike(move, fault, at))
        return move.end_s

    def _motor_deg(self, steps: float) -> float:
        return self._base_motor_deg + (steps - self._slip) * 360.0 / MOTOR_STEPS_PER_REV

    def _move_done(self) -> None:
        move, self._move = self._move, None
        if move is None:
            return
        self._steps = move.end
        self.platform.stop_at(self._motor_deg(self._steps))
        self._reply(self._move_end_reply)
        backlog, self._backlog = self._backlog, b""
        self._receive(backlog)

    def _strike(self, move: Move, fault: FaultPlan, t: float) -> None:
        if self._move is not move:
            return
        p = round(move.position_at(t))
        if fault.kind == "stall":                   # open-loop: the prompt comes as usual
            log.info("fabscan fw: the platform stalled part way")
            self.platform.stop_at(self._motor_deg(p))
            self._slip += move.end - p
            return
        self._steps = p
        self.platform.stop_at(self._motor_deg(p))
        self._move = None
        self._cancel_events()
        if fault.kind == "hang":
            log.info("fabscan fw: the board hangs in its move loop")
            self.hung = True
        elif fault.kind == "reset":
            log.info("fabscan fw: the board reset itself during a move")
            self._power_up(boot_s=1.0)
        elif fault.kind == "disconnect":
            self._unplug()

    def close(self) -> None:
        """The port closed (the board will reboot): a running move still ends."""
        if self._move is not None:
            self._steps = self._move.end
            self.platform.stop_at(self._motor_deg(self._steps))
            self._move = None
        super().close()
