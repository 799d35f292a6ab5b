"""Run an emulated board on a pseudo-terminal, for programs that open a plain port path.

``with EmulatorPty(firmware) as path: serial.Serial(path)`` -- a thread pumps
bytes between the pty's master side and the firmware, and lets the
firmware's virtual clock follow the wall clock (times ``time_scale``), so
moves take their real (or scaled) time here. A simulated unplug closes the
master side: the program's next read or write fails as with a vanished USB
device. POSIX only.
"""

from __future__ import annotations

import logging
import os
import select
import threading
import time
import tty

from sim.firmware.base import DeviceGone, EmulatedFirmware

log = logging.getLogger(__name__)


class EmulatorPty:
    """An emulated board behind a pseudo-terminal.

    Parameters
    ----------
    firmware : EmulatedFirmware
        E.g. ``sim.firmware.boot_firmware("horus", "bench")``.
    time_scale : float
        Virtual seconds per wall-clock second (10 makes moves ten times faster).
    """

    def __init__(self, firmware: EmulatedFirmware, *, time_scale: float = 1.0) -> None:
        if not time_scale > 0:
            raise ValueError(f"time_scale must be positive, got {time_scale}")
        self.firmware = firmware
        self.time_scale = float(time_scale)
        self.path: str | None = None
        self._master = self._slave = -1
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> str:
        """Start pumping; returns the slave device path (e.g. ``/dev/pts/3``)."""
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)          # no echo, no CR/LF translation: bytes pass unchanged
        self.path = os.ttyname(self._slave)
        self._thread = threading.Thread(target=self._pump, name=f"emulator-pty {self.path}", daemon=True)
        self._thread.start()
        log.debug("emulator on %s", self.path)
        return self.path

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        for fd in (self._master, self._slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = -1
        self.firmware.close()

    def __enter__(self) -> str:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _pump(self) -> None:
        fw, master = self.firmware, self._master
        last = time.monotonic()
        while not self._stop.is_set():
            readable, _, _ = select.select([master], [], [], 0.002)
            now = time.monotonic()
            fw.clock.advance((now - last) * self.time_scale)
            last = now
            try:
                if readable:
                    data = os.read(master, 4096)
                    if data:
                        fw.write(data)
                out = fw.read()
                if out:
                    os.write(master, out)
            except DeviceGone:
                break
            except OSError as e:         # the other side went away
                log.debug("emulator pty %s: %s", self.path, e)
                break
            if fw.disconnected:
                break
        if fw.disconnected:
            log.info("emulator pty %s: simulated unplug", self.path)
            os.close(master)
            self._master = -1
