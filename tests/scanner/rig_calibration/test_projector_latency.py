"""Projector latency against the simulated rig, with a test-only camera that delays frames."""

from collections import deque

import numpy as np
import pytest

from calibration.errors import ScannerError
from drivers.camera import Camera
from drivers.frame import Frame
from drivers.projector import Projector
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


# --- shown whole: tearing -------------------------------------------------------------------------------
class Screen:
    """A projector image a camera sees directly (8x smaller), ``delay`` frames late; with ``tear``, the first
    frame showing a new pattern has its top half from the new one over the bottom half of the old one (a
    buffer swap in the middle of a refresh); ``jitter``: changes (by number) that come one frame later."""

    def __init__(self, *, delay: int = 1, tear: bool = True, jitter: tuple[int, ...] = ()):
        self.delay, self.tear, self.jitter = delay, tear, set(jitter)
        self.frames = 0
        self.shown: list[tuple[int, np.ndarray]] = [(-100, np.zeros((192, 256), np.uint8))]

    def image_at(self, n: int) -> np.ndarray:
        visible = [(t, img) for k, (t, img) in enumerate(self.shown)
                   if t + self.delay + (1 if k in self.jitter else 0) <= n]
        t, img = visible[-1]
        lag = self.delay + (1 if len(visible) - 1 in self.jitter else 0)
        if self.tear and n == t + lag and len(visible) > 1:
            old = visible[-2][1]
            img = np.vstack([img[:96], old[96:]])
        return img


class ScreenProjector(Projector):
    def __init__(self, screen: Screen):
        super().__init__("screen projector")
        self.screen = screen
        self.vsync = not screen.tear

    def _resolution(self):
        return (256, 192)

    def _show(self, image):
        self.screen.shown.append((self.screen.frames, np.asarray(image)))


class ScreenCamera(Camera):
    def __init__(self, screen: Screen):
        super().__init__("screen camera", exposure_s=0.01, gain=1.0)
        self.screen = screen
        self.rng = np.random.default_rng(0)

    def _resolution(self):
        return (32, 24)

    def _capture(self, timeout_s):
        n = self.screen.frames
        self.screen.frames += 1
        img = self.screen.image_at(n)[::8, ::8].astype(float) * 0.7 + 20 + self.rng.normal(0, 1, (24, 32))
        return Frame(np.clip(img, 0, 255).astype(np.uint8), 0.01 * n, n, 0.01, 1.0)


def test_torn_frames_while_settling_are_counted_and_not_kept():
    screen = Screen(delay=1, tear=True)
    with ScreenCamera(screen) as cam, ScreenProjector(screen) as proj:
        result = measure_latency(cam, proj, cycles=2, max_frames=6)
    assert result.frames == 2                     # the torn frame (index 1) is not counted as settled
    assert result.torn_frames == 4 and result.vsync is False
    assert result.quality()["torn_frames"] == 4


def test_a_whole_pattern_has_no_torn_frames():
    screen = Screen(delay=1, tear=False)
    with ScreenCamera(screen) as cam, ScreenProjector(screen) as proj:
        result = measure_latency(cam, proj, cycles=2, max_frames=6)
    assert result.frames == 1 and result.torn_frames == 0 and result.vsync is True


def test_a_change_that_comes_late_with_a_torn_frame_is_covered_by_the_latency():
    """One change comes a frame late and is torn on the way: the latency is the largest over the
    changes (not their median), so capture discards that torn frame too; the torn frames are counted."""
    screen = Screen(delay=0, tear=True, jitter=(6,))
    with ScreenCamera(screen) as cam, ScreenProjector(screen) as proj:
        result = measure_latency(cam, proj, cycles=2, max_frames=6)
    assert result.per_change_frames == (1, 1, 2, 1) and result.frames == 2
    assert result.torn_frames == 4 and result.vsync is False
