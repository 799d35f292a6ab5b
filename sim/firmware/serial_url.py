"""The ``sim-horus://`` and ``sim-fabscan://`` pyserial URL schemes.

``serial.serial_for_url("sim-horus://NAME?fault=stall&move=2")`` returns a
pyserial port object wired to an emulated board (:mod:`sim.firmware.registry`
explains NAME). Options: ``fault`` (see :mod:`sim.firmware.faults`), ``after``,
``move``, ``at``, ``delay`` (seconds, for ``fault=slow``), and ``version``
(the firmware: ``0.2``/``0.1`` for Horus, ``v.20190211``/``v.20170318`` for
FabScan). It behaves like a real port in *virtual* time: a read with a timeout
lets the board's clock run until the data is there or the timeout has passed,
and returns at once in wall time; an unplugged board raises
:class:`serial.SerialException` like a vanished USB device.

pyserial finds handlers as modules ``<package>.protocol_<scheme>``;
:func:`install` adds this module under both scheme names to
``serial.protocol_handler_packages`` (importing :mod:`sim.firmware` does it).
"""

from __future__ import annotations

import logging
import sys
import urllib.parse
from collections.abc import Callable

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from sim.firmware.base import DeviceGone, EmulatedFirmware
from sim.firmware.faults import FaultPlan
from sim.firmware.registry import boot_firmware

log = logging.getLogger(__name__)

SCHEMES = {"sim-horus": "horus", "sim-fabscan": "fabscan"}
_PACKAGE = "sim.firmware"
_OPTIONS = ("fault", "after", "move", "at", "delay", "version")


def parse_url(url: str) -> tuple[str, str, FaultPlan | None, dict]:
    """(firmware kind, board name, fault plan, firmware settings) of a ``sim-...://NAME?options`` URL."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in SCHEMES:
        raise SerialException(f"expected a URL like 'sim-horus://NAME' or 'sim-fabscan://NAME', got {url!r}")
    query = urllib.parse.parse_qs(parts.query, keep_blank_values=True)
    unknown = sorted(set(query) - set(_OPTIONS))
    if unknown:
        raise SerialException(f"unknown option(s) {', '.join(unknown)} in {url!r}; valid: {', '.join(_OPTIONS)}")
    fault = None
    try:
        if "fault" in query:
            fault = FaultPlan(query["fault"][0], after=int(query.get("after", ["0"])[0]),
                              move=int(query["move"][0]) if "move" in query else None,
                              at=float(query.get("at", ["0.5"])[0]), delay_s=float(query.get("delay", ["0"])[0]))
        elif set(query) & {"after", "move", "at", "delay"}:
            raise ValueError("'after', 'move', 'at' and 'delay' need a 'fault'")
    except ValueError as e:
        raise SerialException(f"bad options in {url!r}: {e}") from None
    settings = {"version": query["version"][0]} if "version" in query else {}
    return SCHEMES[parts.scheme], parts.netloc or "default", fault, settings


class Serial(SerialBase):
    """A pyserial port whose other end is an emulated board, in virtual time."""

    def __init__(self, *args, **kwargs) -> None:
        self.firmware: EmulatedFirmware | None = None
        self._boot: Callable[[], EmulatedFirmware] | None = None
        super().__init__(*args, **kwargs)

    @classmethod
    def for_firmware(cls, boot: Callable[[], EmulatedFirmware], *, name: str = "sim-board://test") -> Serial:
        """A closed port whose ``open()`` calls ``boot()`` for a freshly booted firmware (tests)."""
        port = cls()
        port._boot = boot
        port._port = name
        return port

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self._boot is not None:
            self.firmware = self._boot()
        else:
            kind, name, fault, settings = parse_url(self._port)
            try:
                self.firmware = boot_firmware(kind, name, fault=fault, **settings)
            except ValueError as e:
                raise SerialException(f"bad options in {self._port!r}: {e}") from None
        self.is_open = True
        log.debug("opened simulated board %r", self._port)

    def close(self) -> None:
        if self.is_open and self.firmware is not None:
            self.firmware.close()
        self.is_open = False

    def _reconfigure_port(self, *args, **kwargs) -> None:
        """Baud rate, timeouts etc. need no configuring."""

    def _fw(self) -> EmulatedFirmware:
        if not self.is_open or self.firmware is None:
            raise PortNotOpenError()
        if self.firmware.disconnected:
            raise SerialException("device reports readiness to read but returned no data (simulated unplug: "
                                  "device disconnected)")
        return self.firmware

    @property
    def now_s(self) -> float | None:
        """The board's virtual time (drivers time their waits with it: :meth:`SerialConnection.now_s`)."""
        return None if self.firmware is None else self.firmware.clock.now_s

    @property
    def in_waiting(self) -> int:
        return self._fw().available

    def _wait(self, ready) -> None:
        """Let virtual time pass until ``ready()`` or the read timeout has passed."""
        fw = self._fw()
        clock = fw.clock
        deadline = None if self._timeout is None else clock.now_s + self._timeout
        while not ready():
            nxt = fw.next_event_s()
            if deadline is not None and (nxt is None or nxt > deadline):
                if deadline > clock.now_s:
                    clock.advance(deadline - clock.now_s)
                self._fw()
                return
            if nxt is None:           # a blocking read nothing will ever answer: do not hang
                log.warning("blocking read on %s with nothing scheduled; returning", self._port)
                return
            if nxt > clock.now_s:
                clock.advance(nxt - clock.now_s)
            self._fw()

    def read(self, size: int = 1) -> bytes:
        fw = self._fw()
        if self._timeout != 0:
            self._wait(lambda: fw.available >= size)
        return fw.read(size)

    def read_until(self, expected: bytes = b"\n", size: int | None = None) -> bytes:
        fw = self._fw()

        def ready() -> bool:
            data = fw.peek()
            return expected in data or (size is not None and len(data) >= size)
        if self._timeout != 0:
            self._wait(ready)
        data = fw.peek()
        i = data.find(expected)
        n = i + len(expected) if i >= 0 else len(data)
        if size is not None:
            n = min(n, size)
        return fw.read(n)

    def write(self, data: bytes) -> int:
        fw = self._fw()
        try:
            fw.write(bytes(data))
        except DeviceGone as e:
            raise SerialException(str(e)) from None
        return len(data)

    def reset_input_buffer(self) -> None:
        self._fw().read()

    def reset_output_buffer(self) -> None:
        self._fw()

    def flush(self) -> None:
        self._fw()

    # Modem lines are not modelled.
    def _update_dtr_state(self) -> None: ...
    def _update_rts_state(self) -> None: ...
    def _update_break_state(self) -> None: ...


def serial_class_for_url(url: str):
    """pyserial's hook: the class to instantiate for ``url``."""
    return url, Serial


def install() -> None:
    """Make pyserial's :func:`serial.serial_for_url` know the ``sim-horus`` and ``sim-fabscan`` schemes."""
    module = sys.modules[__name__]
    for scheme in SCHEMES:
        sys.modules.setdefault(f"{_PACKAGE}.protocol_{scheme}", module)
    if _PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(_PACKAGE)
