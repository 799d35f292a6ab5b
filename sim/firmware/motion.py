"""Trapezoidal stepper moves in virtual time: when they end and where the motor is meanwhile.

Both emulated firmwares move their stepper from rest to rest with a constant
acceleration up to a cruise speed and the same deceleration (a triangle when
the move is too short to reach the speed), as GRBL's planner and the
AccelStepper library do. Units are whatever the firmware counts in (degrees
or steps); time is in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Move:
    """A move from ``start`` to ``end`` beginning at virtual time ``start_s``."""

    start_s: float
    start: float
    end: float
    speed: float
    acceleration: float

    def __post_init__(self) -> None:
        if not self.speed > 0 or not self.acceleration > 0:
            raise ValueError(f"a move needs a positive speed and acceleration, got {self.speed}, "
                             f"{self.acceleration}")

    @property
    def distance(self) -> float:
        return abs(self.end - self.start)

    def _ramp(self) -> tuple[float, float]:
        """(time to reach the peak speed, peak speed)."""
        v, a, d = self.speed, self.acceleration, self.distance
        if d >= v * v / a:
            return v / a, v
        t = math.sqrt(d / a)
        return t, a * t

    @property
    def duration_s(self) -> float:
        if self.distance == 0.0:
            return 0.0
        t_ramp, v_peak = self._ramp()
        cruise = self.distance - v_peak * t_ramp          # distance covered at the peak speed
        return 2.0 * t_ramp + cruise / v_peak

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def position_at(self, t_s: float) -> float:
        """Where the motor is at virtual time ``t_s``."""
        total = self.duration_s
        t = min(max(t_s - self.start_s, 0.0), total)
        if total == 0.0:
            return self.end
        t_ramp, v_peak = self._ramp()
        a = self.acceleration
        if t <= t_ramp:
            s = 0.5 * a * t * t
        elif t <= total - t_ramp:
            s = 0.5 * a * t_ramp * t_ramp + v_peak * (t - t_ramp)
        else:
            r = total - t
            s = self.distance - 0.5 * a * r * r
        return self.start + math.copysign(s, self.end - self.start)

    def velocity_at(self, t_s: float) -> float:
        """The speed (>= 0, in the move's units per second) at virtual time ``t_s``."""
        total = self.duration_s
        t = t_s - self.start_s
        if total == 0.0 or t <= 0.0 or t >= total:
            return 0.0
        t_ramp, v_peak = self._ramp()
        return min(self.acceleration * t, v_peak, self.acceleration * (total - t))
