"""An emulated Ciclop board running the Horus firmware (GRBL 0.9 based), as its sources behave.

Written from the firmware's sources, not from the driver (``docs/firmware.md`` cites the files):

- Power-up (the Arduino reboots when its port is opened): bytes received during
  the bootloader's ``boot_s`` are lost, then the banner
  ``\\r\\nHorus 0.2 ['$' for help]\\r\\n``. The machine position starts at 0.
- ``\\x18`` (soft reset, any time): stops everything, forgets the line being
  received and the feed rate, switches the lasers off (``laser_init`` on every
  reset) and keeps the machine position and the settings. A reset during a move
  prints ``ALARM: Abort during cycle`` first, waits 0.5 s (input meanwhile is
  lost), then the banner and ``['$H'|'$X' to unlock]``: G-code is refused with
  ``error: Alarm lock`` until ``$X``.
- Real-time characters, picked off the stream: ``?`` status
  ``<Idle|Run|Queue|Hold|Alarm,MPos:x,y,z,WPos:x,y,z>``; ``!`` feed hold (the
  move decelerates to a stop: ``Hold``, then ``Queue``); ``~`` resumes it.
- Lines end at CR or LF; spaces, control characters and ``(comments)`` are
  dropped, letters upper-cased; a line over 79 characters is ``error: Line
  overflow``. Every line is answered by ``ok`` or ``error: ...``; an empty line
  by nothing. ``G1X<deg>`` is answered as soon as the move is queued (with
  ``ok_when_done``, as Horus 0.1 does, only when the planner is empty).
- Settings live in EEPROM (kept across resets and reopening): ``$100`` steps
  per degree (8.889), ``$110`` maximum rate (180 deg/s), ``$120`` acceleration
  (180 deg/s^2). The planner caps every feed at ``$110``; ``$$`` lists them all.
- Moves are whole steps (``lround(X * $100)``), from rest to rest with a
  trapezoidal profile. ``M70``/``M71`` ``T<n>`` switch laser n (1-4); a
  laser left on for 255 s switches itself off; the last laser command is
  re-applied to laser ``T`` by any later line with a ``T`` word (``M50T2``
  after ``M71T1`` switches laser 2 on). ``M50T<pin>`` prints the light sensor.

The stepper is open-loop: the emulated platform follows the motor's steps,
and a ``stall`` fault (a blocked platform) makes it lag while the firmware
counts the move as done, as the real board cannot know.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass

from sim.firmware.base import EmulatedFirmware
from sim.firmware.faults import FaultPlan
from sim.firmware.motion import Move

log = logging.getLogger(__name__)

FOREIGN_BANNER = b"\r\nGrbl 0.9j ['$' for help]\r\n"
ALARM_ABORT = b"ALARM: Abort during cycle\r\n"
ALARM_DELAY_S = 0.5                  # report_alarm_message(): delay_ms(500)
LOCK = b"['$H'|'$X' to unlock]\r\n"
LINE_BUFFER_SIZE = 80                # protocol.h: a line holds at most 79 characters
LASER_TIMEOUT_S = 255                # laser_control.c: a laser is switched off after 255 s on
HARDWARE_STEPS_PER_REV = 3200        # a 200-step motor at 1/16 microstepping drives the platform directly
#: EEPROM defaults (defaults.h, DEFAULTS_HORUS): setting number -> value, in the units ``$$`` prints.
DEFAULT_SETTINGS = {0: 10, 1: 25, 2: 0, 3: 6, 4: 0, 5: 0, 6: 0, 10: 3, 11: 0.02, 12: 0.002, 13: 0, 14: 1,
                    20: 0, 21: 0, 22: 0, **{100 + a: 16 / 1.8 for a in range(3)},
                    **{110 + a: 180.0 for a in range(3)}, **{120 + a: 180.0 for a in range(3)},
                    **{130 + a: 1080.0 for a in range(3)}}
_HELP = (b"$$ (view settings)\r\n$# (view # parameters)\r\n$G (view parser state)\r\n$I (view build info)\r\n"
         b"$N (view startup blocks)\r\n$x=value (save setting)\r\n$Nx=line (save startup block)\r\n"
         b"$C (check gcode mode)\r\n$X (kill alarm lock)\r\n~ (cycle start)\r\n! (feed hold)\r\n"
         b"? (current status)\r\nctrl-x (reset)\r\n")
_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)")      # GRBL's read_float: no exponent
_REALTIME = b"\x18?!~"


def _err(text: str) -> bytes:
    return f"error: {text}\r\n".encode()


def _code(number: int) -> bytes:
    return _err(f"Invalid gcode ID:{number}")


def banner(version: str) -> bytes:
    return f"\r\nHorus {version} ['$' for help]\r\n".encode()


def settings_listing(s: dict) -> bytes:
    """What ``$$`` prints (report.c: report_grbl_settings, including its '$22 ... pull-off' line)."""
    def b2(v):
        return format(int(v) & 0xFF, "08b")

    def f3(v):
        return f"{float(v):.3f}"
    lines = [f"$0={int(s[0])} (step pulse, usec)", f"$1={int(s[1])} (step idle delay, msec)",
             f"$2={int(s[2])} (step port invert mask:{b2(s[2])})", f"$3={int(s[3])} (dir port invert mask:{b2(s[3])})",
             f"$4={int(s[4])} (step enable invert, bool)", f"$5={int(s[5])} (limit pins invert, bool)",
             f"$6={int(s[6])} (probe pin invert, bool)", f"$10={int(s[10])} (status report mask:{b2(s[10])})",
             f"$11={f3(s[11])} (junction deviation, deg)", f"$12={f3(s[12])} (arc tolerance, deg)",
             f"$13={int(s[13])} (report inches, bool)", f"$14={int(s[14])} (auto start, bool)",
             f"$20={int(s[20])} (soft limits, bool)", f"$21={int(s[21])} (hard limits, bool)",
             f"$22={int(s[22])} (homing pull-off, mm)"]
    what = (", step/deg", " max rate, deg/sec", " accel, deg/sec^2", " max travel, deg")
    for k, unit in enumerate(what):
        for a, axis in enumerate("xyz"):
            lines.append(f"${100 + 10 * k + a}={f3(s[100 + 10 * k + a])} ({axis}{unit})")
    return ("\r\n".join(lines) + "\r\n").encode()


@dataclass
class _Hold:
    """A feed hold: the move decelerating from ``v0`` at ``t0`` to a stop at ``stop`` (steps) at ``stop_s``."""

    move: Move
    t0: float
    p0: float
    v0: float
    stop: float
    stop_s: float
    targets: tuple[int, ...]            # where the held move and those queued after it were going

    def position_at(self, t: float) -> float:
        if t >= self.stop_s:
            return self.stop
        dt = t - self.t0
        sign = math.copysign(1.0, self.move.end - self.move.start)
        return self.p0 + sign * (self.v0 * dt - 0.5 * self.move.acceleration * dt * dt)


class HorusFirmware(EmulatedFirmware):
    """The Horus firmware of a Ciclop board.

    Parameters
    ----------
    version : str
        What the banner says ("0.2"; "0.1" also answers every line only when its moves are done).
    eeprom : dict, optional
        The board's settings (number -> value); kept by the caller across reopening. Default: a copy of
        :data:`DEFAULT_SETTINGS`.
    ok_when_done : bool, optional
        Answer each line only once the planner is empty (default: for version 0.1).
    boot_s : float
        Time from power-up (opening the port) to the banner; input meanwhile is lost.
    ldr_dark, ldr_per_laser : int
        Light sensor reading with the lasers off, and what each laser adds.
    **kwargs
        ``clock``, ``platform``, ``faults`` of :class:`EmulatedFirmware`.
    """

    def __init__(self, *, version: str = "0.2", eeprom: dict | None = None, ok_when_done: bool | None = None,
                 boot_s: float = 1.0, ldr_dark: int = 60, ldr_per_laser: int = 350, **kwargs) -> None:
        super().__init__(**kwargs)
        self.version = str(version)
        self.settings = eeprom if eeprom is not None else dict(DEFAULT_SETTINGS)
        for k, v in DEFAULT_SETTINGS.items():
            self.settings.setdefault(k, v)
        self.ok_when_done = (self.version == "0.1") if ok_when_done is None else bool(ok_when_done)
        self.ldr_dark, self.ldr_per_laser = int(ldr_dark), int(ldr_per_laser)
        self.motor_enabled = False
        self._laser_token = [0, 0, 0, 0]
        self._power_up(boot_s)

    # --- power, resets ---------------------------------------------------------------------------
    def _power_up(self, boot_s: float) -> None:
        """main(): ``memset(&sys)``: position 0 where the motor stands, no alarm (homing is disabled)."""
        self.alarm = False
        self._pos_steps = 0                              # sys.position when no move runs
        self._zero_motor_deg = self.platform.motor_deg    # motor angle at position 0 ...
        self._slip_steps = 0.0                           # ... less the steps a stalled motor lost
        self._reset_state()
        self._deaf_until_s = self.clock.now_s + boot_s
        self._schedule(self._deaf_until_s, lambda: self._emit(self._banner()))

    def _reset_state(self) -> None:
        """What every reset re-initialises (gc_init, laser_init, plan_reset, the line buffer)."""
        self.feed_deg_s = 0.0
        self.motion = 0                                  # modal G0 (seek) after gc_init
        self.modal_laser = False
        self._moves: list[Move] = []
        self._hold: _Hold | None = None
        self._line = bytearray()
        self._comment = False
        self._deferred: bytes | None = None             # a reply waiting for the planner (ok_when_done)
        self._pending_input = bytearray()
        for i in range(len(self.platform.lasers_on)):
            self._set_laser(i, False)

    def _banner(self) -> bytes:
        return FOREIGN_BANNER if self.faults.wrong_banner else banner(self.version)

    def _soft_reset(self) -> None:
        now = self.clock.now_s
        moving = self._state() in ("Run", "Hold")
        self._pos_steps = round(self._position_steps(now))   # mc_reset: the steppers stop where they are
        self._move_platform()
        self._cancel_events()
        self._reset_state()
        if moving:
            self.alarm = True
            self._reply(ALARM_ABORT)
            self._deaf_until_s = now + ALARM_DELAY_S
            self._schedule(self._deaf_until_s, lambda: self._emit(self._banner() + LOCK))
        else:
            self._reply(self._banner() + (LOCK if self.alarm else b""))

    # --- position ----------------------------------------------------------------------------------
    @property
    def steps_per_deg(self) -> float:
        return float(self.settings[100])

    def _running(self, now: float) -> Move | None:
        for m in self._moves:
            if m.start_s <= now < m.end_s:
                return m
        return None

    def _position_steps(self, now: float) -> float:
        if self._hold is not None:
            return self._hold.position_at(now)
        m = self._running(now)
        return self._pos_steps if m is None else m.position_at(now)

    def _move_platform(self, steps: float | None = None) -> None:
        """The platform follows the motor: ``steps`` (default: where the firmware counts) less what it lost."""
        steps = self._pos_steps if steps is None else steps
        self.platform.stop_at(self._zero_motor_deg + (steps - self._slip_steps) * 360.0 / HARDWARE_STEPS_PER_REV)

    def _state(self) -> str:
        now = self.clock.now_s
        if self.alarm:
            return "Alarm"
        if self._hold is not None:
            return "Hold" if now < self._hold.stop_s else "Queue"
        if self._running(now) is not None:
            return "Run"
        return "Queue" if self._moves else "Idle"

    def _status_report(self) -> None:
        p = round(self._position_steps(self.clock.now_s)) / self.steps_per_deg
        self._emit(f"<{self._state()},MPos:{p:.3f},0.000,0.000,WPos:{p:.3f},0.000,0.000>\r\n".encode())

    # --- input --------------------------------------------------------------------------------------
    def _receive(self, data: bytes) -> None:
        for byte in data:
            if self.clock.now_s < self._deaf_until_s:
                continue                                 # booting, or printing an alarm: input is lost
            c = bytes([byte])
            if c == b"\x18":
                self._soft_reset()
            elif c == b"?":
                self._status_report()
            elif c == b"!":
                self._feed_hold()
            elif c == b"~":
                self._cycle_start()
            elif self._deferred is not None:
                self._pending_input += c                 # waiting for the planner: the line waits in the buffer
            else:
                self._take(c)

    def _take(self, c: bytes) -> None:
        """protocol_main_loop's filter, one character."""
        if c in (b"\r", b"\n"):
            line = bytes(self._line).decode("ascii", errors="replace")
            self._line.clear()
            self._comment = False
            self._execute(line)
        elif self._comment:
            self._comment = c != b")"
        elif c[0] <= 0x20 or c == b"/":
            pass
        elif c == b"(":
            self._comment = True
        elif len(self._line) >= LINE_BUFFER_SIZE - 1:
            self._reply(_err("Line overflow"))
            self._line.clear()
            self._comment = False
        else:
            self._line += c.upper()

    # --- lines --------------------------------------------------------------------------------------
    def _execute(self, line: str) -> None:
        if not line:
            return
        log.debug("horus fw: %r", line)
        if line.startswith("$"):
            reply = self._system(line)
        elif self.alarm:
            reply = _err("Alarm lock")
        else:
            reply = self._gcode(line)
        if self.ok_when_done and self._moves:            # protocol_buffer_synchronize() before answering
            self._deferred = reply
            return
        self._reply(reply)

    def _system(self, line: str) -> bytes:
        busy = self._state() in ("Run", "Hold", "Queue")
        if line == "$":
            return _HELP + b"ok\r\n"
        if line == "$$":
            return _err("Not idle") if self._state() in ("Run", "Hold") else \
                settings_listing(self.settings) + b"ok\r\n"
        if line == "$X":
            if self.alarm:
                self.alarm = False
                return b"[Caution: Unlocked]\r\nok\r\n"
            return b"ok\r\n"
        if line == "$G":
            return f"[G{self.motion} G54 T0 F{self.feed_deg_s * 60:.0f}.]\r\nok\r\n".encode()
        if busy:
            return _err("Not idle")
        if line == "$H":
            return _err("Setting disabled")
        m = re.fullmatch(r"\$(\d+\.?\d*)=(.*)", line)
        if m is None:
            return _err("Invalid statement")
        value = _FLOAT.fullmatch(m.group(2))
        if value is None:
            return _err("Bad number format")
        key, v = int(float(m.group(1))), float(value.group())
        if v < 0:
            return _err("Value < 0")
        if key == 0 and v < 3:
            return _err("Value < 3 usec")
        if key == 20 and v and not self.settings.get(22):
            return _err("Homing not enabled")
        if key not in DEFAULT_SETTINGS and key not in (23, 24, 25, 26, 27):
            return _err("Invalid statement")
        self.settings[key] = v
        return b"ok\r\n"

    def _words(self, line: str) -> list[tuple[str, float]] | bytes:
        words, i = [], 0
        while i < len(line):
            letter = line[i]
            if not "A" <= letter <= "Z":
                return _err("Expected command letter")
            m = _FLOAT.match(line, i + 1)
            if m is None:
                return _err("Bad number format")
            words.append((letter, float(m.group())))
            i = m.end()
        return words

    def _gcode(self, line: str) -> bytes:
        words = self._words(line)
        if isinstance(words, bytes):
            return words
        motion, reset_position, motor, laser, ldr = None, False, None, None, False
        values: dict[str, float] = {}
        for letter, v in words:
            whole = math.trunc(v)
            if letter in "GM" and round(100 * (v - whole)) > 0:
                return _code(23)                         # a non-integer command value
            if letter == "G":
                if whole in (0, 1):
                    if motion is not None:
                        return _code(24)                 # two motion commands
                    motion = whole
                elif whole == 50:
                    reset_position = True
                else:
                    return _err("Unsupported command")
            elif letter == "M":
                if whole in (17, 18):
                    motor = whole == 17
                elif whole in (70, 71):
                    laser = whole == 71
                elif whole == 50:
                    ldr = True
                elif whole not in (0, 2):
                    return _err("Unsupported command")
            elif letter in "FTX":
                if letter in values:
                    return _code(25)                     # word repeated
                if letter in "FT" and v < 0:
                    return _err("Value < 0")
                values[letter] = v
            else:
                return _err("Unsupported command")
        mode = self.motion if motion is None else motion
        feed = values.get("F", self.feed_deg_s)
        if (motion is not None or "X" in values) and mode == 1 and feed == 0.0:
            return _err("Undefined feed rate")
        # Execute, in gc_execute_line's order.
        if motion is not None:
            self.motion = motion
        self.feed_deg_s = feed
        if reset_position:
            self._reset_position()
        if "X" in values:
            rate = self.settings[110] if mode == 0 else min(feed, self.settings[110])
            self._queue_move(values["X"], rate)
        if laser is not None:
            self.modal_laser = laser
        t = int(values.get("T", 0))
        if 1 <= t <= 4:                                   # laser_run(T, modal laser) on every line
            self._set_laser(t - 1, self.modal_laser)
        if motor is not None:
            self.motor_enabled = motor
        if ldr:
            lit = sum(bool(x) for x in self.platform.lasers_on)
            return f"{self.ldr_dark + self.ldr_per_laser * lit}\r\nok\r\n".encode()
        return b"ok\r\n"

    # --- lasers ---------------------------------------------------------------------------------------
    def _set_laser(self, index: int, on: bool) -> None:
        if index >= len(self.platform.lasers_on):
            return
        was = self.platform.lasers_on[index]
        if on and not was:
            token = self._laser_token[index]
            self._schedule(self.clock.now_s + LASER_TIMEOUT_S,
                           lambda: self._laser_timeout(index, token))
        if not on:
            self._laser_token[index] += 1
        self.platform.set_laser(index, on)

    def _laser_timeout(self, index: int, token: int) -> None:
        if self._laser_token[index] == token and self.platform.lasers_on[index]:
            log.info("horus fw: laser %d switched off after %d s", index + 1, LASER_TIMEOUT_S)
            self._set_laser(index, False)

    # --- moves ----------------------------------------------------------------------------------------
    def _reset_position(self) -> None:
        """G50: the current position becomes 0 (the platform does not move)."""
        now = self.clock.now_s
        p = round(self._position_steps(now))
        self._zero_motor_deg += (p - self._slip_steps) * 360.0 / HARDWARE_STEPS_PER_REV
        self._slip_steps = 0.0
        self._pos_steps -= p
        self._moves = [Move(m.start_s, m.start - p, m.end - p, m.speed, m.acceleration) for m in self._moves]

    def _queue_move(self, x_deg: float, rate_deg_s: float) -> None:
        spd = self.steps_per_deg
        start = self._moves[-1].end if self._moves else self._pos_steps
        target = round(x_deg * spd)
        if target == start or self._hold is not None:
            return
        start_s = max(self.clock.now_s, self._moves[-1].end_s if self._moves else 0.0)
        # The planner's floor (MINIMUM_FEED_RATE, 1 deg/min); an acceleration of 0 never gets anywhere.
        move = Move(start_s, start, target, max(rate_deg_s, 1.0 / 60) * spd, max(self.settings[120], 1e-6) * spd)
        self._moves.append(move)
        self.moves_started += 1
        fault = self.faults.move_fault(self.moves_started, self.commands_done)
        if fault is not None:
            t = move.start_s + fault.at * move.duration_s
            self._schedule(t, lambda: self._strike(move, fault, t))
        self._schedule(move.end_s, lambda: self._finish(move))

    def _finish(self, move: Move) -> None:
        if move not in self._moves:
            return                                        # cancelled by a hold or a reset
        self._moves.remove(move)
        self._pos_steps = move.end
        self._move_platform()
        if not self._moves and self._deferred is not None:
            reply, self._deferred = self._deferred, None
            self._reply(reply)
            pending, self._pending_input = bytes(self._pending_input), bytearray()
            self._receive(pending)

    def _strike(self, move: Move, fault: FaultPlan, t: float) -> None:
        if move not in self._moves:
            return
        p = move.position_at(t)
        if fault.kind == "stall":                     # open-loop: the motor loses the rest, the count goes on
            log.info("horus fw: the platform stalled at %.0f of %.0f steps", p - move.start, move.end - move.start)
            self._move_platform(p)
            self._slip_steps += move.end - p
        elif fault.kind == "hang":
            self._start_hold(t)
        elif fault.kind == "reset":
            log.info("horus fw: the board reset itself during a move (brown-out)")
            self._pos_steps = round(p)
            self._move_platform()
            self._cancel_events()
            self._power_up(boot_s=1.0)
        elif fault.kind == "disconnect":
            self._pos_steps = round(p)
            self._move_platform()
            self._moves.clear()
            self._unplug()

    def _feed_hold(self) -> None:
        if self._running(self.clock.now_s) is not None and self._hold is None:
            self._start_hold(self.clock.now_s)

    def _start_hold(self, t: float) -> None:
        move = self._running(t)
        if move is None:
            return
        v = move.velocity_at(t)
        a = move.acceleration
        p = move.position_at(t)
        sign = math.copysign(1.0, move.end - move.start)
        if v * v / (2 * a) >= abs(move.end - p) - 1e-9 and move is self._moves[-1]:
            return                                       # already braking to its end: the move just ends
        stop = p + sign * v * v / (2 * a)
        targets = tuple(m.end for m in self._moves if m.end_s > t)
        self._hold = _Hold(move, t, p, v, stop, t + v / a, targets)
        self._moves = []
        self._schedule(t + v / a, lambda: self._move_platform(round(stop)))

    def _cycle_start(self) -> None:
        hold = self._hold
        if hold is None or self.clock.now_s < hold.stop_s:
            return
        self._hold = None
        self._pos_steps = round(hold.stop)
        spd = self.steps_per_deg
        for target in hold.targets:
            self._queue_move(target / spd, hold.move.speed / spd)

    def close(self) -> None:
        """The port closed: queued moves still run to their end (the board is not reset)."""
        for m in list(self._moves):
            self._finish(m)
        super().close()
