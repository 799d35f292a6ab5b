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
from sim.firmware.faults import FaultInjector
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
        self._events: list[tuple[float, int, Callable[[], None], bool]] = []
        self._seq = itertools.count()
        self.commands_done = 0
        self.moves_started = 0
        self.disconnected = False
        self.hung = False                 # stuck in a loop: reads nothing, says nothing (until power-cycled)
        self._held = b""                  # a reply held back until after the next one (fault "swap")

    # Transport side.
    def write(self, data: bytes) -> None:
        self.update()
        if self.disconnected:
            raise DeviceGone("simulated unplug: the device disconnected")
        if not self.hung:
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
        while self._events and self._events[0][0] <= self.clock.now_s and not self.disconnected:
            _, _, action, _ = heapq.heappop(self._events)
            action()

    # Firmware side.
    def _schedule(self, t_s: float, action: Callable[[], None], *, wire: bool = False) -> None:
        """Run ``action`` at virtual time ``t_s``; ``wire``: bytes already on their way (a reset keeps them)."""
        heapq.heappush(self._events, (float(t_s), next(self._seq), action, wire))

    def _cancel_events(self) -> None:
        """Forget what the board had planned (moves, prompts, timers); bytes already sent still arrive."""
        self._events = [e for e in self._events if e[3]]
        heapq.heapify(self._events)

    def _emit(self, data: bytes) -> None:
        """Send ``data`` (dropped when the board is silent or hung; late when it is slow)."""
        if not data:
            return
        if self.hung or self.faults.silent(self.commands_done):
            log.debug("%s: silent, dropping %r", type(self).__name__, data)
            return
        delay = self.faults.delay_s
        if delay > 0:
            self._schedule(self.clock.now_s + delay, lambda: self._out.extend(data), wire=True)
        else:
            self._out += data

    def _reply(self, data: bytes) -> None:
        """The answer to one command line; counts the command and applies reply faults."""
        data, held = self.faults.reply(self.commands_done, data)
        if held:
            self._held += data
        else:
            self._emit(data)
            if self._held:
                held_back, self._held = self._held, b""
                self._emit(held_back)
        self.commands_done += 1

    def _unplug(self) -> None:
        log.info("%s: simulated unplug at t=%.3f s", type(self).__name__, self.clock.now_s)
        self.disconnected = True
        self._events.clear()

    def _receive(self, data: bytes) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """The host closed the port."""
        self._cancel_events()
