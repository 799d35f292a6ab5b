"""The common machinery of the emulated boards: bytes in, bytes out, events in virtual time.

A firmware is a state machine. The transport (:mod:`sim.firmware.serial_url`,
:mod:`sim.firmware.pty`) hands it the bytes the host wrote (:meth:`write`),
collects what it has to say (:meth:`read`) and lets virtual time pass on its
:class:`~sim.clock.VirtualClock`. Things that happen later (a move ending, a
prompt after a blocking move, a simulated unplug) are scheduled events; they
take effect lazily whenever the firmware is next touched and the clock has
reached them, however the clock got there (a transport waiting, a simulated
camera exposing). :meth:`next_event_s` tells a waiting transport how far it
may jump.
"""

from __future__ import annotations

import heapq
import itertools
import logging
from collections.abc import Callable

from sim.clock import VirtualClock
from sim.firmware.faults import GARBAGE, FaultInjector
from sim.firmware.platform import Platform

log = logging.getLogger(__name__)


class DeviceGone(Exception):
    """The emulated device was unplugged: the transport must fail like a real port."""


class EmulatedFirmware:
    """Base of the emulated boards.

    Parameters
    ----------
    clock : VirtualClock
    platform : Platform
        The physical turntable and lasers the board drives.
    faults : FaultInjector, optional
    """

    def __init__(self, *, clock: VirtualClock, platform: Platform, faults: FaultInjector | None = None) -> None:
        self.clock = clock
        self.platform = platform
        self.faults = faults or FaultInjector(None)
        self._out = bytearray()
        self._events: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()
        self.commands_done = 0
        self.moves_started = 0
        self.disconnected = False

    # Transport side.
    def write(self, data: bytes) -> None:
        self.update()
        if self.disconnected:
            raise DeviceGone("simulated unplug: the device disconnected")
        self._receive(bytes(data))

    def read(self, size: int | None = None) -> bytes:
        self.update()
        n = len(self._out) if size is None else min(size, len(self._out))
        data = bytes(self._out[:n])
        del self._out[:n]
        return data

    def peek(self) -> bytes:
        self.update()
        return bytes(self._out)

    @property
    def available(self) -> int:
        self.update()
        return len(self._out)

    def next_event_s(self) -> float | None:
        """Virtual time of the next scheduled event, if any."""
        self.update()
        return self._events[0][0] if self._events else None

    def update(self) -> None:
        """Carry out every event the clock has reached, in time order."""
        now = self.clock.now_s
        while self._events and self._events[0][0] <= now and not self.disconnected:
            _, _, action = heapq.heappop(self._events)
            action()

    # Firmware side.
    def _schedule(self, t_s: float, action: Callable[[], None]) -> None:
        heapq.heappush(self._events, (float(t_s), next(self._seq), action))

    def _cancel_events(self) -> None:
        self._events.clear()

    def _emit(self, data: bytes) -> None:
        """Output of the current command (dropped when the board is hung)."""
        if self.faults.silent(self.commands_done):
            log.debug("%s: hung, dropping %r", type(self).__name__, data)
            return
        self._out += data

    def _reply(self, data: bytes) -> None:
        """The answer to one command line; counts the command and applies reply faults."""
        if self.faults.garble(self.commands_done):
            data = GARBAGE
        self._emit(data)
        self.commands_done += 1

    def _unplug(self) -> None:
        log.info("%s: simulated unplug at t=%.3f s", type(self).__name__, self.clock.now_s)
        self.disconnected = True
        self._cancel_events()

    def _receive(self, data: bytes) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """The host closed the port."""
        self._cancel_events()
