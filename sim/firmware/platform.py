"""The physical turntable an emulated board drives: motor angle in, the world's true angle out.

The same mechanical model as :mod:`sim.devices.turntable`: the platform's true angle is

    true = motor + backlash + error + drive(motor)

with ``backlash`` 0 after a move in the positive direction and
``+backlash_deg`` after a negative one (the stage starts as if it had last
moved positively), and ``error`` drawn from N(0, ``angle_error_std_deg``) at
the end of every move (seeded). The motor angle is physical: it survives the
firmware being reset or reopened, as the platform does not move when a board
reboots. The numbers come from the world's :class:`~sim.rig_config.SimRigConfig`
(``backlash_deg``, ``angle_error_std_deg``, and the drive's periodic error of
:func:`sim.world.mechanics.drive_error_deg`); a free-standing platform (no world)
is ideal unless told otherwise.
"""

from __future__ import annotations

import logging

import numpy as np

from sim.world import mechanics
from sim.world.scene import World

log = logging.getLogger(__name__)


class Platform:
    """A turntable platform, optionally rotating a :class:`~sim.world.scene.World`.

    Parameters
    ----------
    world : World, optional
        Receives the true angle in ``world.true_angle_deg`` and the laser
        states in ``world.lasers_on``.
    seed : int
        Seeds the per-move errors.
    backlash_deg, angle_error_std_deg : float, optional
        Override the world's values (defaults: the world's config, or 0).
    """

    def __init__(self, world: World | None = None, *, seed: int = 0, backlash_deg: float | None = None,
                 angle_error_std_deg: float | None = None) -> None:
        self.world = world
        cfg = world.config if world is not None else None
        self.backlash_deg = float(backlash_deg if backlash_deg is not None else
                                  (cfg.backlash_deg if cfg is not None else 0.0))
        self.angle_error_std_deg = float(angle_error_std_deg if angle_error_std_deg is not None else
                                         (cfg.angle_error_std_deg if cfg is not None else 0.0))
        self._rng = np.random.default_rng([int(seed), 7])
        self._true_deg = float(world.true_angle_deg) if world is not None else 0.0
        self.motor_deg = self._true_deg
        self._backlash_now_deg = 0.0
        self._error_deg = 0.0
        self.lasers_on = world.lasers_on if world is not None else [False, False]

    @property
    def true_angle_deg(self) -> float:
        return self.world.true_angle_deg if self.world is not None else self._true_deg

    def stop_at(self, motor_deg: float) -> None:
        """The motor came to rest at ``motor_deg`` (the end of a move, or where it was interrupted)."""
        delta = motor_deg - self.motor_deg
        if delta == 0.0:
            return
        self._backlash_now_deg = self.backlash_deg if delta < 0 else 0.0
        self._error_deg = (float(self._rng.normal(0.0, self.angle_error_std_deg))
                           if self.angle_error_std_deg > 0 else 0.0)
        self.motor_deg = float(motor_deg)
        true = self.motor_deg + self._backlash_now_deg + self._error_deg
        if self.world is not None:
            true += mechanics.drive_error_deg(self.world.config, self.motor_deg)
        if self.world is not None:
            self.world.true_angle_deg = true
        else:
            self._true_deg = true
        log.debug("platform: motor %.4f deg, true %.4f deg", self.motor_deg, true)

    def set_laser(self, index: int, on: bool) -> None:
        if 0 <= index < len(self.lasers_on):
            self.lasers_on[index] = bool(on)
