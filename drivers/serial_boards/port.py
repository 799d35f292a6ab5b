"""A line-oriented serial connection on pyserial, with errors that say what to do.

The board drivers (:mod:`drivers.serial_boards.horus`, :mod:`drivers.serial_boards.fabscan`) *have* one of
these. It opens a port path (``/dev/ttyUSB0``, ``COM3``) or any pyserial URL
(``loop://``, ``spy:///dev/ttyUSB0``, ``rfc2217://host:port``, the simulated
boards' ``sim-horus://`` ...) through :func:`serial.serial_for_url`, or uses a
pyserial object it is given (tests, PyMeasure-style adapters).

All waiting happens inside pyserial reads with a timeout (never ``time.sleep``):
on a real port that is real time, and an emulated port that keeps virtual time
lets exactly that much virtual time pass, so the same driver code runs against
hardware and emulators unchanged. :meth:`SerialConnection.now_s` reads the
port's clock (a port object with a ``now_s`` attribute keeps its own time, as
the emulated boards' do; otherwise ``time.monotonic``), so time spent waiting
for slow replies counts against a move's budget too.

pyserial errors become :class:`~drivers.errors.DeviceError` s naming the
device, the port, what the driver was doing and the way out; an empty read
becomes a :class:`~drivers.errors.DeviceTimeoutError`.
"""

from __future__ import annotations

import logging
import time
from typing import Self

import serial

from drivers.errors import DeviceError, DeviceNotOpenError, DeviceTimeoutError

log = logging.getLogger(__name__)

_CHUNK = 4096


class DeviceDisconnectedError(DeviceError):
    """The connection to a device broke (unplugged, switched off, USB reset)."""


def port_label(port: str | serial.SerialBase) -> str:
    """A short name of ``port`` for messages: the path or URL."""
    if isinstance(port, str):
        return port
    return str(getattr(port, "port", None) or getattr(port, "name", None) or type(port).__name__)


class SerialConnection:
    """A serial line to one device: send commands, read reply lines with timeouts.

    Parameters
    ----------
    port : str or serial.SerialBase
        A port path or pyserial URL (opened by :meth:`open`), or a pyserial
        object (opened by :meth:`open` if closed; closed by :meth:`close` only
        if this connection opened it).
    device : str
        What is on the other end, for messages ("the Horus board").
    baudrate : int
    timeout_s : float
        Default time to wait for a reply line.
    line_ending : str
        Appended to every command sent with :meth:`send`.
    """

    def __init__(self, port: str | serial.SerialBase, *, device: str, baudrate: int = 115200,
                 timeout_s: float = 2.0, line_ending: str = "\r\n") -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        self._port = port
        self.device = device
        self.label = port_label(port)
        self.baudrate = int(baudrate)
        self.timeout_s = float(timeout_s)
        self.line_ending = line_ending
        self._serial: serial.SerialBase | None = None
        self._owns = False
        self._buffer = bytearray()
        self.broken = False

    # Lifetime.
    @property
    def is_open(self) -> bool:
        return self._serial is not None

    def open(self) -> None:
        if self._serial is not None:
            return
        self.broken = False
        self._buffer.clear()
        try:
            if isinstance(self._port, str):
                ser = serial.serial_for_url(self._port, baudrate=self.baudrate, timeout=self.timeout_s,
                                            write_timeout=self.timeout_s, do_not_open=True)
                ser.open()
                self._owns = True
            else:
                ser = self._port
                self._owns = not ser.is_open
                if self._owns:
                    ser.open()
        except ValueError as e:   # pyserial: unknown URL scheme or bad setting
            raise DeviceError(f"cannot open {self.device} on {self.label}: {e}. Give a port path such as "
                              f"/dev/ttyUSB0 or a pyserial URL (simulated boards: import sim.firmware first)"
                              ) from None
        except (serial.SerialException, OSError) as e:
            raise DeviceError(f"cannot open {self.device} on {self.label}: {e}. Check that it is plugged in "
                              f"and powered and that this is its port (scanner devices lists the serial "
                              f"ports), then resume the session") from None
        self._serial = ser
        log.debug("opened %s on %s", self.device, self.label)

    def close(self) -> None:
        ser, self._serial = self._serial, None
        if ser is not None and self._owns:
            try:
                ser.close()
            except (serial.SerialException, OSError) as e:
                log.debug("closing %s: %s", self.label, e)

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def now_s(self) -> float:
        """The time on the port's clock: its own (an emulated port's virtual time), else the monotonic clock."""
        t = getattr(self._serial, "now_s", None)
        return float(t) if isinstance(t, (int, float)) else time.monotonic()

    # I/O.
    def _port_or_raise(self) -> serial.SerialBase:
        if self._serial is None:
            raise DeviceNotOpenError(f"the connection to {self.device} on {self.label} is not open")
        return self._serial

    def _lost(self, e: Exception, doing: str) -> DeviceDisconnectedError:
        self.broken = True
        return DeviceDisconnectedError(
            f"lost the connection to {self.device} on {self.label} while {doing} ({e}): was it unplugged "
            f"or switched off? Reconnect it, then resume the session")

    def _set_timeout(self, ser: serial.SerialBase, timeout_s: float) -> None:
        if ser.timeout != timeout_s:
            ser.timeout = timeout_s

    def send(self, text: str) -> None:
        """Write ``text`` followed by the line ending."""
        self.send_bytes((text + self.line_ending).encode("ascii"), doing=f"sending {text!r}")

    def send_bytes(self, data: bytes, *, doing: str | None = None) -> None:
        ser = self._port_or_raise()
        log.debug("%s <- %r", self.label, data)
        try:
            ser.write(data)
            ser.flush()
        except serial.SerialTimeoutException as e:
            raise DeviceTimeoutError(f"{self.device} on {self.label} did not accept data within "
                                     f"{self.timeout_s:g} s ({e}): is it powered? Then resume the session"
                                     ) from None
        except (serial.SerialException, OSError) as e:
            raise self._lost(e, doing or f"sending {data!r}") from None

    def discard_input(self) -> bytes:
        """Drop whatever was received and not read yet (stale replies); returns it, so that a driver can
        tell a stale reply from a line that matters (a board's reset banner)."""
        ser = self._port_or_raise()
        try:
            waiting = ser.in_waiting
            stale = bytes(self._buffer) + (ser.read(waiting) if waiting else b"")
            ser.reset_input_buffer()
        except (serial.SerialException, OSError) as e:
            raise self._lost(e, "clearing its input") from None
        if stale:
            log.debug("%s: discarded %r", self.label, stale)
        self._buffer.clear()
        return stale

    def _pop_line(self) -> str | None:
        i = self._buffer.find(b"\n")
        if i < 0:
            return None
        raw = bytes(self._buffer[:i + 1])
        del self._buffer[:i + 1]
        log.debug("%s -> %r", self.label, raw)
        return raw.decode("ascii", errors="replace").strip("\r\n")

    def read_line(self, *, timeout_s: float | None = None, waiting_for: str = "a reply") -> str:
        """The next line received (without its line ending), waiting up to ``timeout_s``.

        Raises
        ------
        DeviceTimeoutError
            Nothing (or only part of a line) arrived in time.
        DeviceDisconnectedError
            The port failed (unplugged).
        """
        line = self._pop_line()
        if line is not None:
            return line
        t = self.timeout_s if timeout_s is None else float(timeout_s)
        ser = self._port_or_raise()
        try:
            self._set_timeout(ser, t)
            self._buffer += ser.read_until(b"\n")
        except (serial.SerialException, OSError) as e:
            raise self._lost(e, f"waiting for {waiting_for}") from None
        line = self._pop_line()
        if line is not None:
            return line
        raise self._timed_out(t, waiting_for)

    def _timed_out(self, t: float, waiting_for: str) -> DeviceTimeoutError:
        if self._buffer:
            partial = bytes(self._buffer)
            self._buffer.clear()
            return DeviceTimeoutError(
                f"incomplete reply {partial!r} from {self.device} on {self.label} within {t:g} s (waiting "
                f"for {waiting_for}): is the baud rate ({self.baudrate}) right? Then resume the session")
        return DeviceTimeoutError(
            f"no reply from {self.device} on {self.label} within {t:g} s (waiting for {waiting_for}): "
            f"is it powered and is this its port? Then resume the session")

    def read_line_or_prompt(self, prompt: bytes, *, timeout_s: float | None = None,
                            waiting_for: str = "a reply") -> str:
        """The next line, or ``prompt`` when the device's output continues with it (a prompt need not end
        its line: the FabScan firmware prints ``>`` alone). A line ending right after the prompt, if it
        has arrived, goes with it. Each read waits at most ``timeout_s``; at most three reads are made.

        Raises :class:`DeviceTimeoutError` / :class:`DeviceDisconnectedError` as :meth:`read_line`.
        """
        t = self.timeout_s if timeout_s is None else float(timeout_s)
        for _ in range(3):
            if self._buffer.startswith(prompt):
                del self._buffer[:len(prompt)]
                for ending in (b"\r\n", b"\n"):
                    if self._buffer.startswith(ending):
                        del self._buffer[:len(ending)]
                        break
                log.debug("%s -> %r (prompt)", self.label, prompt)
                return prompt.decode("ascii", errors="replace")
            if (line := self._pop_line()) is not None:
                return line
            ser = self._port_or_raise()
            before = len(self._buffer)
            try:
                self._set_timeout(ser, t)
                if self._buffer:
                    self._buffer += ser.read_until(b"\n")
                else:
                    self._buffer += ser.read(1)
            except (serial.SerialException, OSError) as e:
                raise self._lost(e, f"waiting for {waiting_for}") from None
            if len(self._buffer) == before:
                break                        # nothing more came within the timeout
        if self._buffer.startswith(prompt) or b"\n" in self._buffer:
            return self.read_line_or_prompt(prompt, timeout_s=t, waiting_for=waiting_for)
        raise self._timed_out(t, waiting_for)

    def wait(self, duration_s: float, *, doing: str = "waiting") -> list[str]:
        """Let ``duration_s`` pass listening to the line; returns the complete lines that arrived."""
        if duration_s > 0:
            ser = self._port_or_raise()
            try:
                self._set_timeout(ser, float(duration_s))
                self._buffer += ser.read(_CHUNK)
            except (serial.SerialException, OSError) as e:
                raise self._lost(e, doing) from None
        lines = []
        while (line := self._pop_line()) is not None:
            lines.append(line)
        return lines
