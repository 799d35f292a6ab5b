"""The base of every device: a named lifetime managed as a context manager."""

from __future__ import annotations

import logging
from types import TracebackType

from drivers.errors import DeviceNotOpenError

log = logging.getLogger(__name__)


class Device:
    """A device with an explicit lifetime.

    ``open()`` acquires the device (``_open`` hook), ``close()`` releases it
    (``_close`` hook, also after errors). Use it as ``with device: ...``.
    Closing twice is harmless. There is deliberately no ``__del__``.
    """

    def __init__(self, name: str | None = None) -> None:
        self.name = name or type(self).__name__
        self._is_open = False

    @property
    def is_open(self) -> bool:
        return self._is_open

    def open(self) -> Device:
        if not self._is_open:
            log.debug("opening %s", self.name)
            self._open()
            self._is_open = True
        return self

    def close(self) -> None:
        if self._is_open:
            log.debug("closing %s", self.name)
            try:
                self._close()
            finally:
                self._is_open = False

    def __enter__(self):
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _require_open(self) -> None:
        if not self._is_open:
            raise DeviceNotOpenError(f"{self.name} is not open: use it inside 'with {self.name}:' "
                                     f"or call open() first")

    # Hooks for backends.
    def _open(self) -> None:
        """Acquire the hardware. Default: nothing to do."""

    def _close(self) -> None:
        """Release the hardware. Default: nothing to do."""
