"""The OpenCV (UVC/V4L2) camera against a fake VideoCapture: settings, fresh frames, faults."""

import logging
import time

import cv2
import numpy as np
import pytest

from drivers.errors import DeviceError, DeviceTimeoutError
from drivers.opencv_camera import OpenCVCamera


class FakeCapture:
    """A V4L2-like capture: a queue of stale buffered frames, then new frames every ``period_s``.

    Each frame's pixels hold its index, so a test can tell which frame it got.
    ``stamps`` selects driver timestamps on the monotonic clock (V4L2) or none.
    """

    def __init__(self, *, stale=3, period_s=0.01, stamps=True, size=(32, 24), modes=((32, 24),),
                 keeps=("exposure", "gain", "auto"), fail_after=None, stall=False, opened=True):
        self.props = {cv2.CAP_PROP_FRAME_WIDTH: size[0], cv2.CAP_PROP_FRAME_HEIGHT: size[1],
                      cv2.CAP_PROP_AUTO_EXPOSURE: 3.0, cv2.CAP_PROP_EXPOSURE: 156.0,
                      cv2.CAP_PROP_GAIN: 0.0, cv2.CAP_PROP_FPS: 1 / period_s, cv2.CAP_PROP_BUFFERSIZE: 4.0}
        self.modes, self.keeps = modes, keeps
        self.period_s, self.stamps = period_s, stamps
        self.fail_after, self.stall, self.opened = fail_after, stall, opened
        now = time.monotonic()
        self.buffer = [(i, now - 1.0 + i * period_s) for i in range(stale)]   # exposed a second ago
        self.next_index, self.last_start = stale, now
        self.current = None
        self.stuck_stamp = None                 # when set, every new frame carries this old stamp
        self.grabs = 0
        self.sets = []
        self.released = False

    def isOpened(self):
        return self.opened

    def getBackendName(self):
        return "V4L2"

    def set(self, prop, value):
        self.sets.append((prop, value))
        if prop in (cv2.CAP_PROP_FRAME_WIDTH, cv2.CAP_PROP_FRAME_HEIGHT):
            self.props[prop] = value
            w, h = self.props[cv2.CAP_PROP_FRAME_WIDTH], self.props[cv2.CAP_PROP_FRAME_HEIGHT]
            if (w, h) not in self.modes and prop == cv2.CAP_PROP_FRAME_HEIGHT:
                self.props[cv2.CAP_PROP_FRAME_WIDTH], self.props[cv2.CAP_PROP_FRAME_HEIGHT] = self.modes[0]
            return True
        name = {cv2.CAP_PROP_EXPOSURE: "exposure", cv2.CAP_PROP_GAIN: "gain",
                cv2.CAP_PROP_AUTO_EXPOSURE: "auto"}.get(prop)
        if name is None or name in self.keeps:
            self.props[prop] = value
        return True

    def get(self, prop):
        if prop == cv2.CAP_PROP_POS_MSEC:
            return self.current[1] * 1000.0 if (self.stamps and self.current) else 0.0
        return float(self.props.get(prop, 0.0))

    def grab(self):
        self.grabs += 1
        if self.stall:
            time.sleep(0.05)
            return False
        if self.fail_after is not None and self.grabs > self.fail_after:
            return False
        if self.buffer:
            self.current = self.buffer.pop(0)
        else:                                   # wait for the next frame to be exposed and read out
            start = max(time.monotonic(), self.last_start + self.period_s)
            time.sleep(max(0.0, start + self.period_s - time.monotonic()))
            self.current = (self.next_index, start if self.stuck_stamp is None else self.stuck_stamp)
            self.next_index += 1
            self.last_start = start
        return True

    def retrieve(self):
        w, h = int(self.props[cv2.CAP_PROP_FRAME_WIDTH]), int(self.props[cv2.CAP_PROP_FRAME_HEIGHT])
        img = np.zeros((h, w, 3), np.uint8)
        img[..., 0] = self.current[0]           # blue channel (OpenCV images are BGR)
        img[..., 2] = 200
        return True, img

    def release(self):
        self.released = True


def camera(fake, **kw):
    kw.setdefault("exposure_s", 0.005)
    return OpenCVCamera(0, capture_factory=lambda src, api: fake, **kw)


def test_buffered_frames_exposed_before_the_call_are_discarded():
    fake = FakeCapture(stale=3)
    with camera(fake) as cam:
        fake.buffer = [(100 + i, time.monotonic() - 0.5 + i * 0.01) for i in range(3)]  # stale queue
        t0 = time.monotonic()
        frame = cam.capture()
    assert frame.image[0, 0, 2] < 100                       # not one of the stale frames (RGB order)
    assert frame.timestamp_s - 0.005 >= t0                  # exposure started after the call
    assert frame.image[0, 0, 0] == 200                      # BGR converted to RGB


def test_without_driver_timestamps_flush_frames_are_discarded():
    fake = FakeCapture(stale=0, stamps=False)
    with camera(fake, flush_frames=3) as cam:
        fake.buffer = [(100 + i, 0.0) for i in range(3)]
        first = cam.capture()
        second = cam.capture()
    assert first.image[0, 0, 2] < 100                       # the 3 buffered frames were skipped
    assert (first.sequence, second.sequence) == (0, 1)
    assert second.timestamp_s > first.timestamp_s


def test_default_flush_count_follows_the_driver_buffer_count():
    fake = FakeCapture(stale=0, stamps=False)
    fake.props[cv2.CAP_PROP_BUFFERSIZE] = 2.0
    with camera(fake) as cam:
        grabs = fake.grabs
        cam.capture()
    assert fake.grabs - grabs == 3                          # buffer size + 1


def test_manual_exposure_and_gain_are_sent_in_v4l2_units():
    fake = FakeCapture()
    with camera(fake, exposure_s=0.02, gain=32) as cam:
        assert fake.props[cv2.CAP_PROP_AUTO_EXPOSURE] == 1.0      # V4L2_EXPOSURE_MANUAL
        assert fake.props[cv2.CAP_PROP_EXPOSURE] == pytest.approx(200.0)   # 100 µs units
        assert fake.props[cv2.CAP_PROP_GAIN] == 32
        cam.exposure_s = 0.001
        assert fake.props[cv2.CAP_PROP_EXPOSURE] == pytest.approx(10.0)
        assert cam.resolution == (32, 24)


def test_exposure_left_alone_when_not_given():
    fake = FakeCapture()
    with OpenCVCamera(0, capture_factory=lambda s, a: fake) as cam:
        frame = cam.capture()
    assert not any(p in (cv2.CAP_PROP_EXPOSURE, cv2.CAP_PROP_AUTO_EXPOSURE) for p, _ in fake.sets)
    assert frame.exposure_s == pytest.approx(0.0156)           # the camera's own setting, read back


def test_directshow_exposure_is_log2_seconds():
    fake = FakeCapture()
    fake.getBackendName = lambda: "DSHOW"
    fake.props[cv2.CAP_PROP_AUTO_EXPOSURE] = 0.0
    with camera(fake, exposure_s=1 / 64):
        assert fake.props[cv2.CAP_PROP_EXPOSURE] == -6.0


def test_refused_exposure_is_an_error_naming_both_values():
    fake = FakeCapture(keeps=("auto", "gain"))
    with pytest.raises(DeviceError, match=r"did not accept exposure 0\.02 s \(reads back 0\.0156 s\)"):
        camera(fake, exposure_s=0.02).open()
    assert fake.released


def test_refused_setting_is_a_warning_when_not_strict(caplog):
    fake = FakeCapture(keeps=("auto", "exposure"))
    with caplog.at_level(logging.WARNING), camera(fake, gain=10, strict_settings=False) as cam:
        cam.capture()
    assert "did not accept gain 10" in caplog.text


def test_unsupported_resolution_lists_what_the_camera_gives():
    fake = FakeCapture(modes=((32, 24),))
    with pytest.raises(DeviceError, match="does not offer 64x48 .*gives 32x24"):
        camera(fake, width=64, height=48).open()


def test_camera_that_does_not_open():
    with pytest.raises(DeviceError, match="cannot open camera 0.*scanner devices"):
        camera(FakeCapture(opened=False)).open()


def test_disconnect_names_the_camera_and_says_to_resume():
    fake = FakeCapture(stale=0, fail_after=3)
    with camera(fake) as cam:
        cam.capture()
        with pytest.raises(DeviceError, match="camera 0 stopped delivering frames.*reconnect.*resume") as e:
            for _ in range(5):
                cam.capture()
    assert not isinstance(e.value, DeviceTimeoutError)


def test_no_frame_in_time_is_a_timeout():
    fake = FakeCapture(stale=0)
    with camera(fake) as cam:
        fake.stall = True
        with pytest.raises(DeviceTimeoutError, match="no frame within 0.03 s"):
            cam.capture(timeout_s=0.03)


def test_only_stale_frames_until_the_deadline_is_a_timeout():
    fake = FakeCapture(stale=0)
    with camera(fake) as cam:
        fake.stuck_stamp = time.monotonic() - 1.0
        with pytest.raises(DeviceTimeoutError, match="no fresh frame"):
            cam.capture(timeout_s=0.02)


def test_grey_output_and_release_on_close():
    fake = FakeCapture()
    cam = camera(fake, grey=True)
    with cam:
        img = cam.capture().image
    assert img.ndim == 2 and img.dtype == np.uint8
    assert fake.released and not cam.is_open


@pytest.mark.hardware
def test_real_uvc_camera_delivers_fresh_frames():
    from pathlib import Path
    nodes = sorted(Path("/dev").glob("video*"))
    if not nodes:
        pytest.skip("no /dev/video* camera connected")
    with OpenCVCamera(str(nodes[0])) as cam:
        t0 = time.monotonic()
        a, b = cam.capture(), cam.capture()
    assert a.image.size > 0 and b.sequence == a.sequence + 1 and b.timestamp_s > a.timestamp_s >= t0 - 0.5


def test_asking_for_an_exposure_leaves_automatic_mode():
    """Exposure brackets must really change the exposure, also on a camera opened in automatic mode."""
    fake = FakeCapture()
    with OpenCVCamera(0, capture_factory=lambda s, a: fake) as cam:
        cam.exposure_s = 0.004
        frame = cam.capture()
    assert any(p == cv2.CAP_PROP_AUTO_EXPOSURE for p, _ in fake.sets)
    assert frame.exposure_s == pytest.approx(0.004, rel=0.1)
