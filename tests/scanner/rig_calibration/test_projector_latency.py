"""Projector latency against the simulated rig, with a test-only camera that delays frames."""

from collections import deque

import numpy as np
import pytest

from calibration.errors import ScannerError
from drivers.camera import Camera
from drivers.frame import Frame
from drivers.registry import open_rig
from scanner.rig_calibration.projector_latency import measure_latency, settle_frames


class DelayedCamera(Camera):
    """Returns the frame its inner camera took ``delay`` captures earlier (a camera/projector pipeline)."""

    def __init__(self, inner: Camera, delay: int, *, partial: bool = False):
        super().__init__("delayed", exposure_s=inner.exposure_s, gain=inner.gain)
        self.inner, self.delay, self.partial = inner, delay, partial
        self.queue: deque = deque()

    def _open(self):
        self.queue.clear()
        for _ in range(self.delay):
            self.queue.append(self.inner.capture())

    def _resolution(self):
        return self.inner.resolution

    def _capture(self, timeout_s):
        new = self.inner.capture(timeout_s=timeout_s)
        self.queue.append(new)
        old = self.queue.popleft()
        if self.partial and self.delay:
            # The first frame of a change is half exposed to the old pattern and half to the new.
            nxt = self.queue[0]
            mix = ((old.image.astype(np.uint16) + nxt.image) // 2).astype(np.uint8)
            old = Frame(mix, old.timestamp_s, old.sequence, old.exposure_s, old.gain)
        return old


@pytest.fixture
def rig():
    with open_rig("sim", camera_width=64) as r:
        yield r


def test_simulated_rig_has_no_latency(rig):
    result = measure_latency(rig.camera, rig.projector, cycles=2, max_frames=6)
    assert result.frames == 0 and result.per_change_frames == (0, 0, 0, 0)
    assert result.contrast > 20 and 0 < result.lit_fraction < 1
    assert result.frame_period_s > 0


@pytest.mark.parametrize("delay", [1, 3])
def test_delay_is_found(rig, delay):
    with DelayedCamera(rig.camera, delay) as cam:
        result = measure_latency(cam, rig.projector, cycles=2, max_frames=delay + 5)
    assert result.frames == delay
    assert set(result.per_change_frames) == {delay}


def test_half_exposed_frames_are_counted_as_not_settled(rig):
    with DelayedCamera(rig.camera, 2, partial=True) as cam:
        result = measure_latency(cam, rig.projector, cycles=2, max_frames=8)
    assert result.frames == 2


def test_result_stored_in_the_calibration(rig):
    calib = rig.calibration
    assert settle_frames(calib, default=4) == 4
    with DelayedCamera(rig.camera, 2) as cam:
        measure_latency(cam, rig.projector, cycles=1, max_frames=6).store_in(calib)
    assert calib.projector_latency_frames == 2 and settle_frames(calib) == 2
    assert calib.quality["projector_latency"]["per_change_frames"] == [2, 2]
    again = type(calib).from_dict(calib.to_dict())
    assert again.projector_latency_frames == 2


def test_camera_that_does_not_see_the_projector(rig):
    class Dark(DelayedCamera):
        def _capture(self, timeout_s):
            f = self.inner.capture(timeout_s=timeout_s)
            return Frame(np.full_like(f.image, 7), f.timestamp_s, f.sequence, f.exposure_s, f.gain)

    with Dark(rig.camera, 0) as cam, pytest.raises(ScannerError, match="does not see the projector: point it "
                                                                        "at a white surface"):
        measure_latency(cam, rig.projector, cycles=1, max_frames=4)


def test_latency_beyond_max_frames_asks_for_more(rig):
    with DelayedCamera(rig.camera, 5) as cam, pytest.raises(ScannerError, match="raise max_frames"):
        measure_latency(cam, rig.projector, cycles=1, max_frames=7)
