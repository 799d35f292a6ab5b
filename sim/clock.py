"""A virtual clock shared by the simulated devices: time passes only when a device says so.

Frame timestamps and move durations are realistic, but nothing ever sleeps,
so simulated scans run as fast as the renderer allows.
"""

from __future__ import annotations


class VirtualClock:
    """Monotonic simulated time in seconds, starting at ``start_s``."""

    def __init__(self, *, start_s: float = 0.0) -> None:
        self._now_s = float(start_s)

    @property
    def now_s(self) -> float:
        return self._now_s

    def advance(self, duration_s: float) -> float:
        """Let ``duration_s`` (>= 0) pass; returns the new time."""
        if duration_s < 0:
            raise ValueError(f"time cannot go backwards (duration_s={duration_s})")
        self._now_s += float(duration_s)
        return self._now_s
