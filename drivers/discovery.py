"""What is connected: cameras, OAK devices, serial ports and displays.

Each kind has its own lister, which only looks (names from sysfs, USB
descriptors, device lists) and never opens a device for long. A lister that
fails (no permission, a broken library) is logged and skipped, so one broken
source never hides the others; one whose optional library is missing (depthai
for OAK devices, pygame for displays) raises :class:`BackendUnavailable`, whose
one line, saying how to install it, :func:`list_devices` hands back as a note.
Every source is injectable for tests.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from drivers.errors import DeviceError

log = logging.getLogger(__name__)


class BackendUnavailable(DeviceError):
    """A lister's optional library is missing or unusable; the message says how to install it."""

#: USB (VID, PID or None for any) of serial chips and boards that Arduino-based scanners use
#: (Ciclop/Horus: BQ ZUM BT-328 with an FTDI chip; FabScan: Arduino Uno; clones: CH340).
SCANNER_BOARDS: dict[tuple[int, int | None], str] = {
    (0x2341, None): "Arduino",
    (0x2A03, None): "Arduino (arduino.org)",
    (0x1A86, 0x7523): "CH340 USB-serial (Arduino clone)",
    (0x1A86, 0x5523): "CH341 USB-serial (Arduino clone)",
    (0x0403, 0x6001): "FTDI FT232R USB-serial",
    (0x0403, 0x6015): "FTDI FT231X USB-serial (BQ ZUM / Ciclop)",
    (0x10C4, 0xEA60): "CP210x USB-serial",
}


@dataclass(frozen=True)
class DeviceInfo:
    """One connected device.

    Attributes
    ----------
    kind : str
        ``"camera"``, ``"depth camera"``, ``"serial"`` or ``"display"``.
    backend : str
        The driver that opens it: ``"uvc"``, ``"oak"``, ``"serial"``, ``"display"``.
    id : str
        What to pass to that driver (a device path, an OAK device id, a port, a display index).
    description : str
        A human-readable name.
    """

    kind: str
    backend: str
    id: str
    description: str


def v4l2_cameras(*, dev: Path = Path("/dev"), sysfs: Path = Path("/sys/class/video4linux")) -> list[DeviceInfo]:
    """``/dev/video*`` nodes, named from sysfs where present (nothing is opened)."""
    def number(p: Path) -> int:
        m = re.search(r"(\d+)$", p.name)
        return int(m.group(1)) if m else -1

    out = []
    for node in sorted(dev.glob("video*"), key=number):
        if number(node) < 0:
            continue
        info = sysfs / node.name
        name = _read(info / "name") or "V4L2 device"
        index = _read(info / "index")
        extra = f" (node index {index}; 0 is usually the image stream)" if index not in (None, "0") else ""
        out.append(DeviceInfo("camera", "uvc", str(node), name + extra))
    return out


def _read(path: Path) -> str | None:
    try:
        return path.read_text().strip() or None
    except OSError:
        return None


def oak_devices(*, dai=None) -> list[DeviceInfo]:
    """Luxonis OAK devices that depthai can see (USB and network)."""
    if dai is None:
        from drivers.oak.camera import import_depthai

        os.environ.setdefault("DEPTHAI_LEVEL", "error")   # depthai warns loudly when USB is unavailable
        try:
            dai = import_depthai()
        except DeviceError as e:
            raise BackendUnavailable(f"OAK devices are not listed: {e}") from None
    out = []
    for d in dai.Device.getAllAvailableDevices():
        state = str(getattr(d, "state", "")).rsplit(".", 1)[-1].replace("X_LINK_", "").lower()
        desc = f"Luxonis OAK {getattr(d, 'name', '')}".strip()
        out.append(DeviceInfo("depth camera", "oak", d.getDeviceId(), f"{desc} ({state})" if state else desc))
    return out


def board_name(vid: int | None, pid: int | None) -> str | None:
    """The likely board behind a USB serial VID:PID, if it is one scanners use."""
    if vid is None:
        return None
    return SCANNER_BOARDS.get((vid, pid)) or SCANNER_BOARDS.get((vid, None))


def serial_ports(*, comports: Callable[[], Iterable] | None = None) -> list[DeviceInfo]:
    """Serial ports (pyserial), with USB VID:PID, marking likely Arduino / CH340 scanner boards."""
    if comports is None:
        from serial.tools.list_ports import comports
    out = []
    for p in sorted(comports(), key=lambda p: p.device):
        vid, pid = getattr(p, "vid", None), getattr(p, "pid", None)
        if vid is None and getattr(p, "description", None) in (None, "", "n/a"):
            continue                                        # a legacy on-board port with nothing attached
        parts = []
        if p.description and p.description != "n/a":
            parts.append(p.description)
        if vid is not None:
            parts.append(f"USB {vid:04X}:{pid or 0:04X}")
        board = board_name(vid, pid)
        if board:
            parts.append(f"likely scanner controller: {board}")
        out.append(DeviceInfo("serial", "serial", p.device, ", ".join(parts) or "serial port"))
    return out


def displays(*, environ: dict | None = None, sizes: Callable[[], Sequence[tuple[int, int]]] | None = None
             ) -> list[DeviceInfo]:
    """Displays a projector window can open on: from pygame when installed, else from the environment."""
    env = os.environ if environ is None else environ
    missing = None
    if sizes is None:
        from drivers.projector_window import display_sizes, import_pygame
        try:
            import_pygame()
        except DeviceError as e:
            missing = str(e)
        try:
            found = display_sizes()
            import_pygame().display.quit()
        except DeviceError as e:
            log.info("displays: %s", e)
            found = None
    else:
        found = list(sizes())
    if found is not None:
        return [DeviceInfo("display", "display", str(i), f"{w}x{h}") for i, (w, h) in enumerate(found)]
    out = []
    for var, what in (("DISPLAY", "X11 display"), ("WAYLAND_DISPLAY", "Wayland display")):
        if env.get(var):
            out.append(DeviceInfo("display", "display", env[var],
                                  f"{what} (install the projector extra to list screens and sizes)"))
    if not out and sizes is None and missing is not None:
        raise BackendUnavailable(f"displays are not listed: {missing}")
    return out


def default_sources() -> list[Callable[[], list[DeviceInfo]]]:
    return [v4l2_cameras, oak_devices, serial_ports, displays]


def list_devices(*, sources: Sequence[Callable[[], list[DeviceInfo]]] | None = None,
                 notes: list[str] | None = None) -> list[DeviceInfo]:
    """Everything connected, in the order of ``sources`` (cameras, OAKs, serial ports, displays).

    A source that raises is logged and skipped; one whose library is missing adds its one line (how to
    install it) to ``notes``.
    """
    out: list[DeviceInfo] = []
    for source in default_sources() if sources is None else sources:
        try:
            out.extend(source())
        except BackendUnavailable as e:
            if notes is not None:
                notes.append(str(e))
            else:
                log.info("%s", e)
        except Exception as e:  # noqa: BLE001 - one broken source must not hide the others
            log.warning("could not list devices from %s: %s", getattr(source, "__name__", source), e)
    return out
