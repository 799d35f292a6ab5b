"""Emulated turntable/laser boards: the Horus (Ciclop) and FabScan firmwares.

Pure state machines (bytes in, bytes out) in virtual time
(:mod:`sim.firmware.base`), reachable by the real drivers unchanged:

- as pyserial URLs ``sim-horus://NAME?...`` / ``sim-fabscan://NAME?...``
  (:mod:`sim.firmware.serial_url`), for example
  ``HorusBoard("sim-horus://bench?fault=stall&move=2")``;
- on a pseudo-terminal (:mod:`sim.firmware.pty`), for a plain
  ``serial.Serial("/dev/pts/N")``.

NAME binds the board to a simulated world: ``register_world(NAME, world,
clock)`` (see :mod:`sim.firmware.registry`). Faults: :mod:`sim.firmware.faults`.

The URL schemes exist once this package is imported (``import sim.firmware``,
or call :func:`install_url_handlers`); a rig file naming a ``sim-horus://``
port therefore needs the simulator imported before the driver opens it.
"""

from sim.firmware.faults import FaultPlan
from sim.firmware.registry import boot_firmware, register_world, unregister
from sim.firmware.serial_url import install as install_url_handlers

install_url_handlers()

__all__ = ["FaultPlan", "boot_firmware", "install_url_handlers", "register_world", "unregister"]
