"""Device interfaces (Camera, Projector, Turntable, LineLaser) and their backends.

Public methods of the base classes validate their arguments, check the device is
open, log, and then call a small private hook (``_capture``, ``_show``, ...)
that a backend implements. Lifetimes are context managers: ``with camera: ...``
opens and always closes the device. Backends are found by name through the
``scanner.rigs`` entry-point group (see :mod:`drivers.registry`), so simulated
and real devices plug in the same way.
"""

from drivers.camera import Camera
from drivers.device import Device
from drivers.errors import DeviceError, DeviceNotOpenError, DeviceTimeoutError
from drivers.frame import Frame
from drivers.laser import LineLaser
from drivers.projector import Projector
from drivers.rig import Rig
from drivers.turntable import Turntable

__all__ = ["Camera", "Device", "DeviceError", "DeviceNotOpenError", "DeviceTimeoutError", "Frame",
           "LineLaser", "Projector", "Rig", "Turntable"]
