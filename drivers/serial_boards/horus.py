"""The Ciclop scanner's board with the Horus firmware: a turntable and two line lasers.

Protocol (Horus firmware 0.2, derived from GRBL 0.9; 115200 baud; commands end
in CR LF; every command line is answered by ``ok`` or an ``error: ...`` line):

============================  ===============================================
``\\x18`` (soft reset)         answered by the banner ``Horus 0.2 ['$' for help]``
``G1F<deg/s>``                 turntable speed
``G1X<deg>``                   absolute move
``G50``                        the current position becomes zero
``M17`` / ``M18``              motor on / off
``M71T<n>`` / ``M70T<n>``      laser n (1, 2) on / off
``$120=<deg/s^2>``             acceleration
``M50T<pin>``                  read the light sensor: a number line, then ``ok``
``?`` (no line ending)         real-time status ``<Idle,MPos:...>`` / ``<Run,...>``
============================  ===============================================

**How the driver knows a move has finished.** Like GRBL, the firmware answers
``G1X`` with ``ok`` as soon as the move is *queued* in its planner, not when it
ends (the Horus software itself just sleeps after a move). So
:meth:`HorusBoard._move_to` waits for the expected duration of the move (a
trapezoidal profile from the speed and acceleration it set), then polls the
real-time status ``?`` every ``poll_s`` until the board reports ``Idle``. If it
still reports a running move after ``expected * 1.25 + stall_margin_s``, the
move counts as stalled: :class:`~drivers.errors.DeviceTimeoutError`. The next
move then first soft-resets the board (which stops the stuck move), restores
speed, acceleration, motor and lasers, and takes the position the board
reports as the turntable's, so a session can simply retry.

The board is opened through its views (``board.turntable``, ``board.laser``)
or directly; see :mod:`drivers.serial_boards.board`.
"""

from __future__ import annotations

import logging

import serial

from drivers.errors import DeviceError, DeviceTimeoutError
from drivers.serial_boards.board import SerialBoard, move_duration_s
from drivers.serial_boards.port import SerialConnection, port_label

log = logging.getLogger(__name__)

BANNER = "Horus 0.2 ['$' for help]"
_BUSY_STATES = ("Run", "Queue", "Hold")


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
        Time allowed for the banner after the soft reset (an Arduino reboots
        when its port is opened).
    speed_deg_s, acceleration_deg_s2 : float
        Turntable motion settings sent on connection.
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
                 open_timeout_s: float = 3.0, speed_deg_s: float = 200.0, acceleration_deg_s2: float = 200.0,
                 stall_margin_s: float = 2.0, poll_s: float = 0.05, invert: bool = False,
                 name: str | None = None) -> None:
        for key, v in (("speed_deg_s", speed_deg_s), ("acceleration_deg_s2", acceleration_deg_s2),
                       ("open_timeout_s", open_timeout_s), ("poll_s", poll_s)):
            if not v > 0:
                raise ValueError(f"{key} must be positive, got {v}")
        super().__init__(name or f"horus({port_label(port)})", laser_count=2)
        self._conn = SerialConnection(port, device="the Horus board", baudrate=baudrate, timeout_s=timeout_s,
                                      line_ending="\r\n")
        self.open_timeout_s = float(open_timeout_s)
        self.speed_deg_s = float(speed_deg_s)
        self.acceleration_deg_s2 = float(acceleration_deg_s2)
        self.stall_margin_s = float(stall_margin_s)
        self.poll_s = float(poll_s)
        self._sign = -1.0 if invert else 1.0
        self._pos_deg = 0.0
        self._needs_reset = False

    @property
    def port(self) -> str:
        return self._conn.label

    # Connection.
    def _can_talk(self) -> bool:
        return self._conn.is_open and not self._conn.broken

    def _connect(self) -> None:
        self._conn.open()
        try:
            self._handshake()
            self._command("G50")
            self._command(f"$120={_num(self.acceleration_deg_s2)}")
            self._command(f"G1F{_num(self.speed_deg_s)}")
            for n in (1, 2):
                self._command(f"M70T{n}")
        except BaseException:
            self._conn.close()
            raise
        self._pos_deg = 0.0
        self._needs_reset = False
        log.info("connected to the Horus board on %s", self.port)

    def _handshake(self) -> None:
        """Soft-reset the board and check its banner."""
        self._conn.discard_input()
        self._conn.send_bytes(b"\x18", doing="resetting the board")
        while True:
            try:
                line = self._conn.read_line(timeout_s=self.open_timeout_s, waiting_for="its banner after a reset")
            except DeviceTimeoutError as e:
                raise DeviceTimeoutError(f"{e} (a Ciclop board answers a reset with {BANNER!r})") from None
            if not line.strip():
                continue
            if BANNER in line:
                return
            raise DeviceError(
                f"the device on {self.port} answered the reset with {line!r}, not the Horus banner {BANNER!r}: "
                f"this is not a Ciclop board with Horus firmware 0.2 (Horus 0.1 needs a firmware update; "
                f"a different board or baud rate?). Choose the right port or flash the firmware with Horus, "
                f"then resume the session")

    def _disconnect(self) -> None:
        self._conn.close()
        log.info("disconnected from the Horus board on %s", self.port)

    # Commands.
    def _command(self, text: str, *, data_lines: int = 0) -> list[str]:
        """Send one command line; returns its ``data_lines`` data lines once ``ok`` arrives."""
        self._conn.discard_input()
        self._conn.send(text)
        data: list[str] = []
        while True:
            line = self._conn.read_line(waiting_for=f"the reply to {text!r}").strip()
            if not line:
                continue
            if line.startswith("[") and line.endswith("]"):      # GRBL feedback message
                log.info("the Horus board on %s says %s", self.port, line)
                continue
            if line == "ok":
                if len(data) < data_lines:
                    raise DeviceError(f"the Horus board on {self.port} answered {text!r} with 'ok' but no value; "
                                      f"is its firmware Horus 0.2? Then resume the session")
                return data
            if line.startswith("error"):
                raise DeviceError(f"the Horus board on {self.port} rejected {text!r}: {line!r}. Check the "
                                  f"settings given to the driver, then resume the session")
            if BANNER in line:
                raise DeviceError(f"the Horus board on {self.port} reset itself while answering {text!r} (its "
                                  f"banner arrived): its position is lost. Check its power supply, re-home the "
                                  f"turntable and resume the session")
            if len(data) >= data_lines:
                raise DeviceError(f"unexpected reply {line!r} from the Horus board on {self.port} to {text!r}: "
                                  f"a wrong baud rate ({self._conn.baudrate}) or electrical noise? Check the "
                                  f"cable and the baud rate, then resume the session")
            data.append(line)

    def _status(self) -> str:
        """The machine state word of a real-time status report (``Idle``, ``Run``, ...)."""
        return self._status_report()[0]

    def _status_report(self) -> tuple[str, str]:
        """(state word, the rest) of a real-time status report such as ``<Idle,MPos:...>``."""
        self._conn.discard_input()
        self._conn.send_bytes(b"?", doing="asking for its status")
        while True:
            line = self._conn.read_line(waiting_for="a status report").strip()
            if not line or line == "ok":
                continue
            if line.startswith("<") and line.endswith(">"):
                state, _, rest = line[1:-1].partition(",")
                return state.split("|", 1)[0], rest
            raise DeviceError(f"unexpected status report {line!r} from the Horus board on {self.port}: a wrong "
                              f"baud rate or electrical noise? Check the cable, then resume the session")

    # Turntable hooks.
    def _position_deg(self) -> float:
        return self._pos_deg

    def _recover(self) -> None:
        """After a stall: soft-reset the board (stops the move), restore its settings, read its position."""
        log.warning("%s: resetting the board after a stalled move", self.name)
        self._handshake()
        self._command("$X")              # a reset during a move leaves GRBL in alarm: unlock it
        self._command(f"$120={_num(self.acceleration_deg_s2)}")
        self._command(f"G1F{_num(self.speed_deg_s)}")
        self._command("M17" if self.turntable.motor_enabled else "M18")
        for i in range(self.laser.count):
            self._command(f"{'M71' if self.laser.is_on(i) else 'M70'}T{i + 1}")
        state, rest = self._status_report()
        if state != "Idle":
            raise DeviceError(f"the Horus board on {self.port} is still {state!r} after a reset; switch it off and "
                              f"on, reopen the turntable, re-home it and resume the session")
        try:
            machine_deg = float(rest.split("MPos:", 1)[1].split(",", 1)[0])
        except (IndexError, ValueError):
            raise DeviceError(f"the Horus board on {self.port} reported {rest!r} after a reset, without its "
                              f"position; close and reopen the turntable, re-home it and resume") from None
        self._pos_deg = self._sign * machine_deg
        self._needs_reset = False
        log.info("%s: board reset; the turntable stands at %g deg", self.name, self._pos_deg)

    def _move_to(self, angle_deg: float) -> None:
        if self._needs_reset:
            self._recover()
        distance = abs(angle_deg - self._pos_deg)
        if distance == 0.0:
            return
        target = self._sign * angle_deg
        self._command(f"G1X{_num(target)}")
        expected_s = move_duration_s(distance, self.speed_deg_s, self.acceleration_deg_s2)
        self._wait_idle(angle_deg, expected_s)
        self._pos_deg = angle_deg

    def _wait_idle(self, angle_deg: float, expected_s: float) -> None:
        budget_s = 1.25 * expected_s + self.stall_margin_s
        doing = f"the turntable moved to {angle_deg:g} deg"
        waited_s, wait_s = 0.0, expected_s
        while True:
            for line in self._conn.wait(wait_s, doing=doing):
                if line.strip() and line.strip() != "ok":
                    raise DeviceError(f"the Horus board on {self.port} reported {line.strip()!r} while {doing}; "
                                      f"re-home the turntable and resume the session")
            waited_s += wait_s
            state = self._status()
            if state == "Idle":
                log.debug("%s: move to %g deg done after %.2f s (expected %.2f s)", self.name, angle_deg,
                          waited_s, expected_s)
                return
            if state not in _BUSY_STATES:
                raise DeviceError(f"the Horus board on {self.port} is in state {state!r} after a move to "
                                  f"{angle_deg:g} deg; close and reopen the turntable (this resets the board), "
                                  f"re-home it and resume the session")
            if waited_s >= budget_s:
                self._needs_reset = True
                raise DeviceTimeoutError(
                    f"the turntable on {self.port} did not finish its move to {angle_deg:g} deg within "
                    f"{waited_s:.1f} s (expected {expected_s:.1f} s): the motor stalled or the platform is "
                    f"blocked. Clear the platform and resume the session: the next move resets the board "
                    f"first and continues from where the turntable stopped (or close and reopen it)")
            wait_s = self.poll_s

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
        """The light sensor (LDR) reading on analog ``pin`` (``M50T<pin>``)."""
        self._require_connected()
        (value,) = self._command(f"M50T{int(pin)}", data_lines=1)
        try:
            return int(value.strip())
        except ValueError:
            raise DeviceError(f"the Horus board on {self.port} answered the light sensor read with {value!r}, "
                              f"not a number; is its firmware Horus 0.2? Then resume the session") from None
