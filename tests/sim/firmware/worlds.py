"""Small worlds for the emulated boards, and a move time written independently of driver and emulator."""

from __future__ import annotations

import math

import numpy as np

from sim.clock import VirtualClock
from sim.rig_config import SimRigConfig
from sim.world.scene import World


def make_world(**mechanics) -> tuple[World, VirtualClock]:
    """A tetrahedron on an ideal (or ``mechanics``-configured) turntable, and a fresh virtual clock."""
    v = np.array([[0.05, 0, 0], [-0.05, 0.05, 0], [-0.05, -0.05, 0], [0, 0, 0.08]])
    f = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])
    mechanics.setdefault("angle_error_std_deg", 0.0)
    mechanics.setdefault("backlash_deg", 0.0)
    return World(v, f, SimRigConfig(**mechanics)), VirtualClock()


def trapezoid_s(distance: float, speed: float, accel: float) -> float:
    """Rest-to-rest time, written here independently of both the driver and the emulator."""
    ramp_distance = speed * speed / accel                 # distance spent accelerating + braking
    if distance >= ramp_distance:
        return 2 * speed / accel + (distance - ramp_distance) / speed
    return 2 * math.sqrt(distance / accel)
