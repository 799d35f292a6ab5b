"""The simulated line lasers, switched on and off in the shared world and rendered as laser sheets.

The lasers' light is a :class:`~sim.render.laser_sheets.LaserSheetSource` registered in
``world.light_sources``; it lights the scene while ``world.lasers_on[i]``
(which is part of the world's state key, so laser-on and laser-off frames get
their own sensor noise).
"""

from __future__ import annotations

from drivers.laser import LineLaser
from sim.render.laser_sheets import LaserSheetConfig, LaserSheetSource
from sim.world.scene import World


class SimLineLaser(LineLaser):
    """Line lasers whose light the renderer draws (see :mod:`sim.render.laser_sheets`).

    Parameters
    ----------
    world : World
    config : LaserSheetConfig, optional
        Placement and photometry; the default is the Ciclop-like pair.
    seed : int
        Seeds the speckle.
    """

    def __init__(self, world: World, *, config: LaserSheetConfig | None = None, seed: int = 0,
                 name: str | None = None) -> None:
        config = config or LaserSheetConfig()
        super().__init__(name, count=config.count)
        self._world = world
        if len(world.lasers_on) < config.count:
            world.lasers_on.extend([False] * (config.count - len(world.lasers_on)))
        self.source = LaserSheetSource(world, config, seed=seed)
        world.light_sources.append(self.source)

    @property
    def config(self) -> LaserSheetConfig:
        return self.source.config

    def _set_laser(self, index: int, on: bool) -> None:
        self._world.lasers_on[index] = on
