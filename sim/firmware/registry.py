"""Named simulated boards: which world and clock a ``sim-horus://NAME`` port drives.

``register_world(name, world, clock)`` binds a name to a simulated
:class:`~sim.world.scene.World`; every port opened under that name (URL or pty)
gets a freshly booted firmware driving the same physical :class:`Platform`
(an Arduino reboots when its port opens; the platform does not move) and the
same EEPROM (the Horus board's settings survive reopening). An
unregistered name gets a free-standing platform with its own clock, kept for
the life of the process so reopening finds it where it was. One-shot faults
are remembered per name and plan, so a session that resumes after a
simulated unplug or stall does not meet the same fault again.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass, field

from sim.clock import VirtualClock
from sim.firmware.base import EmulatedFirmware
from sim.firmware.fabscan import FabScanFirmware
from sim.firmware.faults import FaultInjector, FaultPlan
from sim.firmware.horus import HorusFirmware
from sim.firmware.platform import Platform
from sim.world.scene import World

FIRMWARES = {"horus": HorusFirmware, "fabscan": FabScanFirmware}


@dataclass
class Board:
    """The physical side of one named simulated board."""

    clock: VirtualClock
    platform: Platform
    injectors: dict[tuple[FaultPlan, ...], FaultInjector] = field(default_factory=dict)
    eeprom: dict = field(default_factory=dict)


_lock = threading.Lock()
_boards: dict[str, Board] = {}


def register_world(name: str, world: World, clock: VirtualClock, *, seed: int = 0) -> Board:
    """Bind ``name`` to ``world`` (platform angle and lasers) and ``clock``; replaces an earlier binding."""
    board = Board(clock=clock, platform=Platform(world, seed=seed))
    with _lock:
        _boards[name] = board
    return board


def board(name: str) -> Board:
    """The board registered under ``name``, or a free-standing one created on first use."""
    with _lock:
        if name not in _boards:
            _boards[name] = Board(clock=VirtualClock(), platform=Platform(None))
        return _boards[name]


def unregister(name: str) -> None:
    with _lock:
        _boards.pop(name, None)


def clear() -> None:
    """Forget every named board (tests)."""
    with _lock:
        _boards.clear()


def boot_firmware(kind: str, name: str, *, fault: FaultPlan | Sequence[FaultPlan] | None = None,
                  **settings) -> EmulatedFirmware:
    """A freshly booted firmware of ``kind`` ("horus", "fabscan") on the board named ``name``.

    ``fault``: one plan or several; one-shot faults are remembered per board and plans.
    ``settings``: keyword arguments of the firmware class (e.g. ``version``, ``boot_s``).
    """
    if kind not in FIRMWARES:
        raise ValueError(f"unknown simulated board {kind!r}; choose one of {', '.join(FIRMWARES)}")
    b = board(name)
    plans = () if fault is None else (fault,) if isinstance(fault, FaultPlan) else tuple(fault)
    with _lock:
        injector = b.injectors.setdefault(plans, FaultInjector(plans)) if plans else FaultInjector(None)
    if kind == "horus":
        settings.setdefault("eeprom", b.eeprom)
    return FIRMWARES[kind](clock=b.clock, platform=b.platform, faults=injector, **settings)
