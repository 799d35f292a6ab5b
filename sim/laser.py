"""The simulated line lasers (two), switched on and off in the shared world.

Only their state is simulated: the renderer does not draw laser lines yet
(a later issue), so frames look the same with the lasers on or off.
"""

from __future__ import annotations

from drivers.laser import LineLaser
from sim.world import World


class SimLineLaser(LineLaser):
    """Two line lasers whose on/off state is recorded in ``World.lasers_on`` (not rendered yet)."""

    def __init__(self, world: World, *, name: str | None = None) -> None:
        super().__init__(name, count=len(world.lasers_on))
        self._world = world

    def _set_laser(self, index: int, on: bool) -> None:
        self._world.lasers_on[index] = on
