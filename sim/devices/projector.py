"""The simulated projector: what it shows lights the shared world.

Two timings (``SimRigConfig.projector_blocking``):

* blocking (the ideal rig): ``show()`` takes ``projector_latency_s`` of virtual time and the
  image is on the output when it returns;
* as a real projector behind a compositor: ``show()`` returns after ``projector_show_s`` and
  the image appears ``projector_latency_s`` plus a jitter (normal, std ``projector_jitter_s``,
  at least 0.2 of the latency) after the call, so frames captured too soon show the previous
  image or a blend (:mod:`sim.render.sensor`). The jitter is seeded by the rig's seed, the
  scene's state, the new image and how often that was shown in that state before, so a resumed
  session sees the same timings as an uninterrupted one.

A blank projector shows black (which leaks ``projector_black_level`` of white); closed, it is dark.
"""

from __future__ import annotations

import hashlib

import numpy as np

from drivers.projector import Projector
from sim.clock import VirtualClock
from sim.world.scene import World


class SimProjector(Projector):
    """A projector whose image is the world's light source."""

    def __init__(self, world: World, clock: VirtualClock, *, seed: int = 0, name: str | None = None) -> None:
        super().__init__(name)
        self._world = world
        self._clock = clock
        self._seed = int(seed)
        self._repeats: dict[bytes, int] = {}

    def _resolution(self) -> tuple[int, int]:
        return (self._world.config.projector_width, self._world.config.projector_height)

    def _put(self, image: np.ndarray | None) -> None:
        cfg = self._world.config
        if cfg.projector_blocking:
            self._world.set_projector_image(image)
            self._clock.advance(cfg.projector_latency_s)
            return
        digest = b"" if image is None else hashlib.blake2b(np.ascontiguousarray(image).tobytes(),
                                                            digest_size=8).digest()
        key = self._world.state_key() + digest
        repeat = self._repeats.get(key, 0)
        self._repeats[key] = repeat + 1
        rng = np.random.default_rng([self._seed, 5, int.from_bytes(key[:7], "little"), repeat])
        delay = max(cfg.projector_latency_s + cfg.projector_jitter_s * float(rng.standard_normal()),
                    0.2 * cfg.projector_latency_s)
        self._world.set_projector_image(image, on_s=self._clock.now_s + delay)
        self._clock.advance(cfg.projector_show_s)

    def _show(self, image: np.ndarray) -> None:
        self._put(image)

    def _blank(self) -> None:
        cfg = self._world.config
        if cfg.projector_black_level > 0:
            w, h = self._resolution()
            self._put(np.zeros((h, w), np.uint8))
        else:
            self._put(None)

    def _close(self) -> None:
        super()._close()
        self._world.set_projector_image(None)
