"""The simulated turntable: a stepper stage with backlash and positioning error.

The motor's own position ``m`` (degrees since power-up) follows the commands
exactly; the device reports the last commanded angle, i.e. ``m - m_home``
(zero where :meth:`home` was called).
The platform's true angle, written into the world, is

    true = m + backlash + error + drive(m)

where ``drive(m)`` is the drive's periodic error (:func:`sim.world.mechanics.drive_error_deg`, 0
on the ideal rig) and ``backlash`` is 0 after a move in the positive direction and
``+backlash_deg`` after a move in the negative direction (the platform lags
behind the motor by the gear play; a zero-length move keeps the previous
direction, and the stage starts as if it had last moved positively), and
``error`` is drawn from N(0, ``angle_error_std_deg``) for every move, seeded
by the seed and the move's target (so a resumed session lands where an
uninterrupted one did; a move to the current position draws no new error). Homing changes the report,
not the platform. The axis's wobble and runout (:mod:`sim.world.mechanics`) follow from the true
angle; the world applies them. Moves take virtual time: distance / speed + settling.
"""

from __future__ import annotations

import logging

import numpy as np

from drivers.turntable import Turntable
from sim.clock import VirtualClock
from sim.world import mechanics
from sim.world.scene import World

log = logging.getLogger(__name__)


class SimTurntable(Turntable):
    """A turntable that rotates the world's object.

    Parameters
    ----------
    world : World
        Receives the true angle.
    clock : VirtualClock
    seed : int
        Seeds the per-move positioning errors.
    """

    def __init__(self, world: World, clock: VirtualClock, *, seed: int = 0, name: str | None = None) -> None:
        super().__init__(name)
        self._world = world
        self._clock = clock
        self._seed = int(seed)
        self._motor_deg = 0.0
        self._home_deg = 0.0
        self._reported_deg = 0.0
        self._backlash_now_deg = 0.0
        self._error_deg = 0.0
        self._update_world()

    @property
    def home_offset_deg(self) -> float:
        """Motor position at which the reported angle is zero (simulator-only)."""
        return self._home_deg

    def _update_world(self) -> None:
        self._world.true_angle_deg = (self._motor_deg + self._backlash_now_deg + self._error_deg
                                      + mechanics.drive_error_deg(self._world.config, self._motor_deg))

    def _position_deg(self) -> float:
        return self._reported_deg

    def _rotate_to(self, angle_deg: float) -> None:
        cfg = self._world.config
        target = angle_deg + self._home_deg
        delta = target - self._motor_deg
        if delta == 0.0:
            self._reported_deg = angle_deg
            return
        self._backlash_now_deg = cfg.backlash_deg if delta < 0 else 0.0
        self._error_deg = self._move_error_deg(target) if cfg.angle_error_std_deg > 0 else 0.0
        self._motor_deg = target
        self._reported_deg = angle_deg
        self._update_world()
        self._clock.advance(abs(delta) / cfg.turntable_speed_deg_s + cfg.turntable_settle_s)
        log.debug("%s: reported %.3f deg, true %.4f deg", self.name, angle_deg, self._world.true_angle_deg)

    def _move_error_deg(self, target_motor_deg: float) -> float:
        """The positioning error of a move to ``target_motor_deg``: seeded by the seed and the target,
        so the same move lands in the same place in any process (a resumed session)."""
        cfg = self._world.config
        key = round(target_motor_deg * 1e6) & 0xFFFFFFFFFFFF
        return float(np.random.default_rng([self._seed, 2, key]).normal(0.0, cfg.angle_error_std_deg))

    def _home(self) -> None:
        self._home_deg = self._motor_deg
        self._reported_deg = 0.0

    def _set_motor(self, enabled: bool) -> None:
        """Energising or releasing the simulated motor does not move the platform."""
