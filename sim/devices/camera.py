"""The simulated camera: frames rendered from the shared world."""

from __future__ import annotations

import hashlib
import logging

import numpy as np

from drivers.camera import Camera
from drivers.errors import DeviceTimeoutError
from drivers.frame import Frame
from sim.clock import VirtualClock
from sim.render.renderer import Renderer

log = logging.getLogger(__name__)


class SimCamera(Camera):
    """A camera whose frames are rendered by a :class:`~sim.render.renderer.Renderer`.

    Parameters
    ----------
    renderer : Renderer
        Renders the world the other simulated devices act on.
    clock : VirtualClock
        Advanced by exposure plus readout per frame; frames are stamped with
        the start of their exposure.
    seed : int
        With the world's state (:meth:`~sim.world.scene.World.state_key`), the
        exposure and gain, and how many frames of that same state this camera
        has taken before, selects the sensor noise; so a frame does not depend
        on how many other frames were taken before it (a resumed session
        recaptures exactly the frames an uninterrupted one took).
    exposure_s, gain : float
        Initial settings (the rig configuration's defaults when built by
        :func:`sim.rig.open_simulated_rig`).
    """

    def __init__(self, renderer: Renderer, clock: VirtualClock, *, seed: int = 0,
                 exposure_s: float = 0.02, gain: float = 1.0, name: str | None = None) -> None:
        super().__init__(name, exposure_s=exposure_s, gain=gain)
        self._renderer = renderer
        self._clock = clock
        self._seed = int(seed)
        self._sequence = 0
        self._readout_s = renderer.world.config.camera_readout_s
        self._repeats: dict[bytes, int] = {}

    def _resolution(self) -> tuple[int, int]:
        return (self._renderer.camera.width, self._renderer.camera.height)

    def _capture(self, timeout_s: float) -> Frame:
        duration_s = self._exposure_s + self._readout_s
        if duration_s > timeout_s:
            raise DeviceTimeoutError(f"{self.name}: a frame takes {duration_s:.3f} s (exposure plus "
                                     f"readout) but the timeout is {timeout_s:.3f} s; raise timeout_s")
        start_s = self._clock.now_s
        key = self._renderer.frame_state_key(start_s, self._exposure_s) + np.float64(self._exposure_s).tobytes() \
            + np.float64(self._gain).tobytes()
        repeat = self._repeats.get(key, 0)
        self._repeats[key] = repeat + 1
        noise_id = int.from_bytes(hashlib.blake2b(key + repeat.to_bytes(4, "little"), digest_size=7).digest(),
                                  "little")
        image = self._renderer.render(exposure_s=self._exposure_s, gain=self._gain,
                                      sequence=noise_id, seed=self._seed, start_s=start_s)
        self._clock.advance(duration_s)
        frame = Frame(image=image, timestamp_s=start_s, sequence=self._sequence,
                      exposure_s=self._exposure_s, gain=self._gain)
        self._sequence += 1
        return frame
