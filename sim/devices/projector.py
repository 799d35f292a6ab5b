"""The simulated projector: what it shows lights the shared world."""

from __future__ import annotations

import numpy as np

from drivers.projector import Projector
from sim.clock import VirtualClock
from sim.world.scene import World


class SimProjector(Projector):
    """A projector whose image is the world's light source.

    Showing an image takes ``projector_latency_s`` of virtual time; while the
    projector is closed or blank the world is lit by ambient light only.
    """

    def __init__(self, world: World, clock: VirtualClock, *, name: str | None = None) -> None:
        super().__init__(name)
        self._world = world
        self._clock = clock

    def _resolution(self) -> tuple[int, int]:
        return (self._world.config.projector_width, self._world.config.projector_height)

    def _show(self, image: np.ndarray) -> None:
        self._world.set_projector_image(image)
        self._clock.advance(self._world.config.projector_latency_s)

    def _blank(self) -> None:
        self._world.set_projector_image(None)
        self._clock.advance(self._world.config.projector_latency_s)

    def _close(self) -> None:
        super()._close()
        self._world.set_projector_image(None)
