"""The line-laser interface."""

from __future__ import annotations

from drivers.device import Device


class LineLaser(Device):
    """One or more line lasers switched on and off by index (0-based)."""

    def __init__(self, name: str | None = None, *, count: int = 1) -> None:
        super().__init__(name)
        if count < 1:
            raise ValueError(f"a LineLaser needs at least one laser, got count={count}")
        self.count = int(count)
        self._on = [False] * self.count

    def set_laser(self, index: int, on: bool) -> None:
        self._require_open()
        if not 0 <= index < self.count:
            raise ValueError(f"laser index {index} out of range: this device has lasers 0..{self.count - 1}")
        self._set_laser(index, bool(on))
        self._on[index] = bool(on)

    def is_on(self, index: int) -> bool:
        return self._on[index]

    def _close(self) -> None:
        for i in range(self.count):
            if self._on[i]:
                self._set_laser(i, False)
                self._on[i] = False

    def _set_laser(self, index: int, on: bool) -> None:
        raise NotImplementedError
