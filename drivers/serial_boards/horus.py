"""The Ciclop scanner's board with the Horus firmware: a turntable and two line lasers.

Protocol (Horus firmware 0.2, derived from GRBL 0.9; 115200 baud; lines end in
CR LF; every line is answered by ``ok`` or an ``error: ...`` line). What the
driver relies on comes from the firmware's sources (``docs/firmware.md``
cites the files), not from what a driver would like:

============================  ===============================================
power-up, ``\\x18``            the banner ``Horus 0.2 ['$' for help]``; a reset
                               *during a move* first prints ``ALARM: Abort
                               during cycle`` and then the banner and
                               ``['$H'|'$X' to unlock]``: G-code is refused
                               (``error: Alarm lock``) until ``$X``. Every
                               reset switches the lasers off.
``$$``                         the settings: ``$100`` steps/deg, ``$110``
                               maximum rate (deg/s), ``$120`` acceleration
                               (deg/s^2), kept in EEPROM
``G1F<deg/s>``                 feed; the planner caps it at ``$110``
``G1X<deg>``                   absolute move, in whole steps (``lround(X*$100)``)
``G50``                        the current position becomes zero
``M17`` / ``M18``              motor on / off
``M71T<n>`` / ``M70T<n>``      laser n (1, 2) on / off
``M50T<pin>``                  the light sensor: a number line, then ``ok``
``?`` (no line ending)         real-time status ``<Idle,MPos:...>``, ``<Run,...>``
============================  ===============================================

**Timing a move from the board's own settings.** On connecting, the driver
reads ``$$`` and times moves with the board's acceleration (``$120``) and the
feed it actually runs at, ``min(speed_deg_s, $110)``; it writes ``$120`` only
when ``acceleration_deg_s2`` is given and differs (an EEPROM write).

**How the driver knows a move has finished.** The firmware answers ``G1X``
with ``ok`` when the move is queued (Horus 0.1 and firmwares built like it
answer only when it has ended; both are accepted). The driver then polls the
real-time status ``?`` until ``Idle`` and takes the position the board reports
(``MPos``, the board's own step count) as the turntable's. A board that still
reports ``Run``/``Hold``/``Queue`` after ``1.25 x`` the expected duration plus
``stall_margin_s`` (a feed hold, e.g. a stray ``!`` on the line) is a
:class:`~drivers.errors.DeviceTimeoutError`; the next move first soft-resets the
board (stopping the move; ``$X`` lifts the alarm), restores feed, motor and
lasers and carries on from the position the board reports.

**What cannot be detected.** The stepper is open-loop: a platform that is
blocked, or a motor that skips steps, is invisible to the firmware, which
counts the move as done and reports the target. The driver detects only what
shows on the wire: no reply, a reply that makes no sense or comes out of turn,
a board that resets itself (its banner), a move that does not end.

**Firmware quirks handled.** A ``T`` word on any line re-applies the last laser
command to laser ``T`` (``M50T2`` after ``M71T1`` switches laser 2 on): after
reading the light sensor the driver restores that laser. A laser left on for
255 s switches itself off (the firmware's safety timer): scans switch the lasers
for every frame, so only a station longer than 4 minutes would meet it.
"""

from __future__ import annotations

import logging
import re

import serial

from drivers.errors import DeviceError, DeviceTimeoutError
from drivers.serial_boards.board import SerialBoard, move_duration_s
from drivers.serial_boards.port import SerialConnection, port_label

log = logging.getLogger(__name__)

BANNER = "Horus 0.2 ['$' for help]"
_BANNER_RE = re.compile(r"(\w+) (\S+) \['\$' for help\]")      # any GRBL-like banner, to name it
_BUSY_STATES = ("Run", "Queue", "Hold")
_SETTING = re.compile(r"^\$(\d+)=(-?\d+(?:\.\d+)?) \([ -~]*\)$")   # '$110=180.000 (x max rate, deg/sec)'
_MAX_LINES = 64            # lines accepted while waiting for one answer (a chattering board is an error)


def _num(value: float) -> str:
    """A G-code number: up to 4 decimals, no trailing zeros, no '-0'."""
    text = f"{value:.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


class HorusBoard(SerialBoard):
    """A Ciclop board running the Horus 0.2 firmware.

    Parameters
    ----------
    port : str or serial.SerialBase
        Port path (``/dev/ttyUSB0``), pyserial URL (``sim-horus://name``), or an
        open pyserial object.
    baudrate : int
    timeout_s : float
        Time allowed for each reply.
    open_timeout_s : float
        Time allowed for the banner after the soft reset.
    boot_s : float
        Time the board may take to boot after its port opens (an Arduino reboots then and
        prints its banner); the driver waits for that banner up to this long.
    speed_deg_s : float
        Turntable feed sent on connection; the board runs at most its ``$110``.
    acceleration_deg_s2 : float, optional
        Write this acceleration to the board (``$120``) if it differs; None: use the board's.
    stall_margin_s : float
        Extra time a move may take beyond 1.25 x its expected duration.
    poll_s : float
        Interval of the status polls while waiting for a move to end.
    invert : bool
        Flip the motor's direction (so positive angles turn counter-clockwise
        seen from above on a board wired the other way).
    name : str, optional
    """

    def __init__(self, port: str | serial.SerialBase, *, baudrate: int = 115200, timeout_s: float = 2.0,
                 open_timeout_s: float = 3.0, boot_s: float = 2.0, speed_deg_s: float = 200.0,
                 acceleration_deg_s2: float | None = None, stall_margin_s: float = 2.0, poll_s: float = 0.05,
                 invert: bool = False, name: str | None = None) -> None:
        for key, v in (("speed_deg_s", speed_deg_s), ("open_timeout_s", open_timeout_s), ("poll_s", poll_s),
                       ("acceleration_deg_s2", 1.0 if acceleration_deg_s2 is None else acceleration_deg_s2)):
            if not v > 0:
                raise ValueError(f"{key} must be positive, got {v}")
        if boot_s < 0 or stall_margin_s < 0:
            raise ValueError(f"boot_s and stall_margin_s must not be negative, got {boot_s}, {stall_margin_s}")
        super().__init__(name or f"horus({port_label(port)})", laser_count=2)
        self._conn = SerialConnection(port, device="the Horus board", baudrate=baudrate, timeout_s=timeout_s,
                                      line_ending="\r\n")
        self.open_timeout_s = float(open_timeout_s)
        self.boot_s = float(boot_s)
        self.speed_deg_s = float(speed_deg_s)
        self.acceleration_deg_s2 = None if acceleration_deg_s2 is None else float(acceleration_deg_s2)
        self.stall_margin_s = float(stall_margin_s)
        self.poll_s = float(poll_s)
        self._sign = -1.0 if invert else 1.0
        self._pos_deg: float | None = 0.0
        self._needs_reset = False
        self._lost = False          # the board reset itself: its count restarted wherever the platform stood
        #: What the board reported on connection: its settings (``$$``) and the feed and acceleration it runs.
        self.settings: dict[int, float] = {}
        self.feed_deg_s = self.speed_deg_s
        self.board_acceleration_deg_s2 = 0.0

    @property
    def port(self) -> str:
        return self._conn.label

    @property
    def steps_per_deg(self) -> float:
        """``$100``, as the whole number of steps per turn it stands for (``$$`` prints 3 decimals:
        8.889 is 3200 steps a turn, 16/1.8 in the firmware)."""
        spd = self.settings.get(100, 3200 / 360)
        per_turn = round(360 * spd)
        return per_turn / 360 if abs(360 * spd - per_turn) < 0.5 else spd

    # Connection.
    def _can_talk(self) -> bool:
        return self._conn.is_open and not self._conn.broken

    def _connect(self) -> None:
        self._conn.open()
        try:
            self._await_boot()
            self._handshake()
            self._unlock_if_alarmed()
            self._read_settings()
            self._command("G50")
            self._configure_motion()
            for n in (1, 2):
                self._command(f"M70T{n}")
        except BaseException:
            self._conn.close()
            raise
        self._pos_deg = 0.0
        self._needs_reset = self._lost = False
        log.info("connected to the Horus board on %s (feed %g deg/s, acceleration %g deg/s^2, %g steps/deg)",
                 self.port, self.feed_deg_s, self.board_acceleration_deg_s2, self.steps_per_deg)

    def _await_boot(self) -> None:
        """An Arduino reboots when its port opens and then prints its banner: wait for it (or boot_s)."""
        if self.boot_s <= 0:
            return
        for _ in range(_MAX_LINES):
            try:
                line = self._conn.read_line(timeout_s=self.boot_s, waiting_for="its banner after power-up")
            except DeviceTimeoutError:
                return                          # a board that does not reboot on opening says nothing
            if _BANNER_RE.search(line):
                self._check_banner(line, "when its port opened")
                return

    def _handshake(self) -> None:
        """Soft-reset the board and wait for its banner (alarm and feedback lines may come first)."""
        self._conn.discard_input()
        self._conn.send_bytes(b"\x18", doing="resetting the board")
        for _ in range(_MAX_LINES):
            try:
                line = self._conn.read_line(timeout_s=self.open_timeout_s, waiting_for="its banner after a reset")
            except DeviceTimeoutError as e:
                raise DeviceTimeoutError(f"{e} (a Ciclop board answers a reset with {BANNER!r})") from None
            text = line.strip()
            if not text:
                continue
            if text.startswith("ALARM:") or (text.startswith("[") and text.endswith("]")):
                log.info("the Horus board on %s says %s", self.port, text)
                continue
            self._check_banner(text, "to a reset")
            return
        raise DeviceError(f"the device on {self.port} keeps sending lines after a reset without the Horus "
                          f"banner {BANNER!r}: is this the Ciclop board at {self._conn.baudrate} baud? Check the "
                          f"port and the baud rate, then resume the session")

    def _check_banner(self, line: str, when: str) -> None:
        if BANNER in line:
            return
        m = _BANNER_RE.search(line)
        other = f"{m.group(1)} {m.group(2)}" if m else None
        hint = ("Horus 0.1 needs a firmware update: flash the current firmware with the Horus software"
                if other == "Horus 0.1" else
                f"{other} is not the Horus firmware 0.2" if other else "a different board or baud rate?")
        raise DeviceError(
            f"the device on {self.port} answered {when} with {line.strip()!r}, not the Horus banner {BANNER!r}: "
            f"this is not a Ciclop board with Horus firmware 0.2 ({hint}). Choose the right port or flash the "
            f"firmware with Horus, then resume the session")

    def _unlock_if_alarmed(self) -> None:
        state, _ = self._status_report()
        if state == "Alarm":
            log.warning("the Horus board on %s is in alarm (it was reset during a move); unlocking it", self.port)
            self._command("$X")

    def _read_settings(self) -> None:
        lines = self._command("$$", data_lines=None)
        settings = {}
        for line in lines:
            m = _SETTING.match(line)
            if m is None:          # a garbled line: its value cannot be trusted to time the moves
                raise DeviceError(f"the Horus board on {self.port} answered '$$' with the line {line!r}, not a "
                                  f"setting: a wrong baud rate ({self._conn.baudrate}) or electrical noise? Check "
                                  f"the cable, then resume the session")
            settings[int(m.group(1))] = float(m.group(2))
        missing = [k for k in (100, 110, 120) if not settings.get(k, 0) > 0]
        if missing:
            raise DeviceError(f"the Horus board on {self.port} did not report its settings "
                              f"{', '.join(f'${k}' for k in missing)} (answering '$$' with {len(lines)} lines): "
                              f"is its firmware Horus 0.2? Then resume the session")
        self.settings = settings

    def _configure_motion(self) -> None:
        """Acceleration (written only if asked and different), then the feed, capped by the board's rate."""
        accel = self.settings[120]
        if self.acceleration_deg_s2 is not None and abs(self.acceleration_deg_s2 - accel) > 1e-3:
            self._command(f"$120={_num(self.acceleration_deg_s2)}")
            accel = self.acceleration_deg_s2
            self.settings[120] = accel
        self.board_acceleration_deg_s2 = accel
        self.feed_deg_s = min(self.speed_deg_s, self.settings[110])
        if self.feed_deg_s < self.speed_deg_s:
            log.info("the Horus board on %s turns at most %g deg/s ($110), not %g", self.port, self.settings[110],
                     self.speed_deg_s)
        self._command(f"G1F{_num(self.feed_deg_s)}")

    def _disconnect(self) -> None:
        self._conn.close()
        log.info("disconnected from the Horus board on %s", self.port)

    # Commands.
    def _command(self, text: str, *, data_lines: int | None = 0, timeout_s: float | None = None) -> list[str]:
        """Send one command line; returns its data lines once ``ok`` arrives.

        ``data_lines``: how many data lines the command prints (None: any number, up to a limit).
        """
        self._discard_stale(f"sending {text!r}")
        self._conn.send(text)
        data: list[str] = []
        limit = _MAX_LINES if data_lines is None else data_lines
        for _ in range(_MAX_LINES + 4):
            line = self._conn.read_line(timeout_s=timeout_s, waiting_for=f"the reply to {text!r}").strip()
            if not line:
                continue
            if line.startswith("[") and line.endswith("]"):      # GRBL feedback message
                log.info("the Horus board on %s says %s", self.port, line)
                continue
            if line == "ok":
                if data_lines is not None and len(data) < data_lines:
                    raise DeviceError(f"the Horus board on {self.port} answered {text!r} with 'ok' but no value; "
                                      f"is its firmware Horus 0.2? Then resume the session")
                return data
            if line.startswith("error"):
                raise DeviceError(f"the Horus board on {self.port} rejected {text!r}: {line!r}. Check the "
                                  f"settings given to the driver, then resume the session")
            if _BANNER_RE.search(line) or line.startswith("ALARM:"):
                raise self._reset_itself(f"while answering {text!r} ({line!r})")
            if len(data) >= limit:
                raise DeviceError(f"unexpected reply {line!r} from the Horus board on {self.port} to {text!r}: "
                                  f"a wrong baud rate ({self._conn.baudrate}) or electrical noise? Check the "
                                  f"cable and the baud rate, then resume the session")
            data.append(line)
        raise DeviceError(f"the Horus board on {self.port} keeps sending lines in answer to {text!r} without "
                          f"'ok': check the cable and the baud rate, then resume the session")

    def _status(self) -> str:
        """The machine state word of a real-time status report (``Idle``, ``Run``, ...)."""
        return self._status_report()[0]

    def _status_report(self) -> tuple[str, str]:
        """(state word, the rest) of a real-time status report such as ``<Idle,MPos:...>``."""
        self._discard_stale("asking for its status")
        self._conn.send_bytes(b"?", doing="asking for its status")
        for _ in range(4):
            line = self._conn.read_line(waiting_for="a status report").strip()
            if not line or line == "ok":
                continue
            if line.startswith("<") and line.endswith(">"):
                state, _, rest = line[1:-1].partition(",")
                return state.split("|", 1)[0], rest
            break
        else:
            line = ""
        if _BANNER_RE.search(line) or line.startswith("ALARM:"):
            raise self._reset_itself(f"({line!r})")
        raise DeviceError(f"unexpected status report {line!r} from the Horus board on {self.port}: a wrong "
                          f"baud rate or electrical noise? Check the cable, then resume the session")

    def _discard_stale(self, doing: str) -> None:
        """Drop unread input before a command, but not a reset: a banner or an alarm line in it means the
        board rebooted (or was reset) since its last reply, even if the line that said so went unread."""
        text = self._conn.discard_input().decode("ascii", errors="replace")
        for line in text.splitlines():
            if _BANNER_RE.search(line) or line.strip().startswith("ALARM:"):
                raise self._reset_itself(f"before {doing} ({line.strip()!r})")

    def _reset_itself(self, detail: str) -> DeviceError:
        """The board rebooted (brown-out, watchdog) or raised an alarm: its step count no longer says where
        the platform is, so every move is refused until the board is reopened."""
        self._pos_deg, self._lost = None, True
        return DeviceError(f"the Horus board on {self.port} reset itself {detail}: the turntable's position is "
                           f"lost. Check its power supply, turn the platform back to its start mark, then resume "
                           f"the session (it reopens the board)")

    def _machine_deg(self, rest: str) -> float:
        try:
            return float(rest.split("MPos:", 1)[1].split(",", 1)[0])
        except (IndexError, ValueError):
            raise DeviceError(f"the Horus board on {self.port} reported {rest!r} without its position; close "
                              f"and reopen the turntable, re-home it and resume") from None

    # Turntable hooks.
    def _position_deg(self) -> float:
        if self._pos_deg is None:
            how = ("turn the platform back to its start mark and reopen the turntable" if self._lost else
                   "move it again (this resets the board and reads its position) or reopen it")
            raise DeviceError(f"{self.name}: the turntable's position on {self.port} is unknown since the last "
                              f"move failed; {how}, then resume the session")
        return self._pos_deg

    def _recover(self) -> None:
        """After a move that did not end: soft-reset the board (stops it), unlock it, restore its state."""
        log.warning("%s: resetting the board after a move that did not end", self.name)
        self._handshake()
        self._unlock_if_alarmed()
        self._command(f"G1F{_num(self.feed_deg_s)}")
        self._command("M17" if self.turntable.motor_enabled else "M18")
        for i in range(self.laser.count):
            self._command(f"{'M71' if self.laser.is_on(i) else 'M70'}T{i + 1}")   # a reset switched them off
        state, rest = self._status_report()
        if state != "Idle":
            raise DeviceError(f"the Horus board on {self.port} is still {state!r} after a reset; switch it off and "
                              f"on, reopen the turntable, re-home it and resume the session")
        self._pos_deg = self._sign * self._machine_deg(rest)
        self._needs_reset = False
        log.info("%s: board reset; the turntable stands at %g deg", self.name, self._pos_deg)

    def _move_to(self, angle_deg: float) -> None:
        if self._lost:
            raise DeviceError(f"{self.name}: the position on {self.port} was lost when the board reset itself; "
                              f"turn the platform back to its start mark and reopen the turntable (resume the "
                              f"session)")
        if self._needs_reset or self._pos_deg is None:
            self._recover()
        distance = abs(angle_deg - self._pos_deg)
        target = self._sign * angle_deg
        if round(target * self.steps_per_deg) == round(self._sign * self._pos_deg * self.steps_per_deg):
            return                                  # the same step: the board would not move
        expected_s = move_duration_s(distance, self.feed_deg_s, self.board_acceleration_deg_s2)
        budget_s = 1.25 * expected_s + self.stall_margin_s
        start_deg, self._pos_deg = self._pos_deg, None      # unknown until the board reports it again
        try:
            # 'ok' comes when the move is queued (0.2) or when it has ended (0.1-style firmwares).
            self._command(f"G1X{_num(target)}", timeout_s=self._conn.timeout_s + budget_s)
            self._wait_idle(start_deg, angle_deg, expected_s, budget_s)
        except DeviceTimeoutError:
            self._needs_reset = True
            raise

    def _wait_idle(self, start_deg: float, angle_deg: float, expected_s: float, budget_s: float) -> None:
        doing = f"the turntable moved to {angle_deg:g} deg"
        waited_s, wait_s, t0 = 0.0, 0.0, self._conn.now_s()
        while True:
            for line in self._conn.wait(wait_s, doing=doing):
                if line.strip() and line.strip() != "ok":
                    raise DeviceError(f"the Horus board on {self.port} reported {line.strip()!r} while {doing}; "
                                      f"re-home the turntable and resume the session")
            # The waits asked for, or the port's clock if more passed (a slow board's replies take time too).
            waited_s = max(waited_s + wait_s, self._conn.now_s() - t0)
            state, rest = self._status_report()
            if state == "Idle":
                self._arrived(start_deg, angle_deg, self._sign * self._machine_deg(rest))
                log.debug("%s: move to %g deg done after %.2f s (expected %.2f s)", self.name, angle_deg,
                          waited_s, expected_s)
                return
            if state not in _BUSY_STATES:
                raise DeviceError(f"the Horus board on {self.port} is in state {state!r} after a move to "
                                  f"{angle_deg:g} deg; close and reopen the turntable (this resets the board), "
                                  f"re-home it and resume the session")
            if waited_s >= budget_s:
                raise DeviceTimeoutError(
                    f"the turntable on {self.port} did not finish its move to {angle_deg:g} deg within "
                    f"{waited_s:.1f} s (expected {expected_s:.1f} s): the board still reports {state!r} (a "
                    f"feed hold, or a board that stopped stepping). Resume the session: the next move resets "
                    f"the board first and continues from where the turntable stopped (or close and reopen it)")
            wait_s = max(expected_s - waited_s, self.poll_s) if wait_s == 0.0 else self.poll_s

    def _arrived(self, start_deg: float, angle_deg: float, reported_deg: float) -> None:
        """Take the board's count as the position, if it is the target's step; else it did not get there.

        A count between the start and the target is where a reset (ours or another program's) stopped
        the steppers; one outside that span cannot come from this move: the board rebooted and counts
        from 0 again, so the position is lost.
        """
        steps_per_turn = 360.0 * self.steps_per_deg
        step = 360.0 / steps_per_turn
        reported_deg = round(reported_deg * steps_per_turn / 360.0) * 360.0 / steps_per_turn   # MPos: 3 decimals
        if abs(reported_deg - angle_deg) > 0.5 * step + 1e-9:
            if not min(start_deg, angle_deg) - step <= reported_deg <= max(start_deg, angle_deg) + step:
                raise self._reset_itself(f"during the move to {angle_deg:g} deg (it counts {reported_deg:.3f} "
                                         f"deg, outside the move from {start_deg:g} deg)")
            self._pos_deg = reported_deg
            raise DeviceError(f"the Horus board on {self.port} stopped at {reported_deg:.3f} deg, not at "
                              f"{angle_deg:.3f} deg: was it reset or sent another move? Re-home the turntable "
                              f"and resume the session")
        self._pos_deg = reported_deg

    def _set_zero(self) -> None:
        self._command("G50")
        self._pos_deg = 0.0

    def _motor(self, enabled: bool) -> None:
        self._command("M17" if enabled else "M18")

    # Laser hook.
    def _laser(self, index: int, on: bool) -> None:
        self._command(f"{'M71' if on else 'M70'}T{index + 1}")

    # Extras.
    def read_light_sensor(self, pin: int) -> int:
        """The light sensor (LDR) reading on analog ``pin`` (``M50T<pin>``).

        The firmware re-applies its last laser command to laser ``pin`` on this line; the driver
        switches that laser back to what it was.
        """
        self._require_connected()
        (value,) = self._command(f"M50T{int(pin)}", data_lines=1)
        if 1 <= pin <= self.laser.count:
            self._laser(pin - 1, self.laser.is_on(pin - 1))
        try:
            return int(value.strip())
        except ValueError:
            raise DeviceError(f"the Horus board on {self.port} answered the light sensor read with {value!r}, "
                              f"not a number; is its firmware Horus 0.2? Then resume the session") from None
