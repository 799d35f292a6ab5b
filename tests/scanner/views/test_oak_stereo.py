"""An OAK as a range source: its on-device depth, or our matcher on its rectified pair (fake depthai device)."""

import time

import cv2
import numpy as np
import pytest

from calibration.errors import ScannerError
from drivers.oak.depth import OakStereoDepth
from scanner.views.oak_stereo import OakStereoOptions, disparity_range, oak_range_scan, rectified_pair_scan
from tests.drivers.oak.fake_dai import RECTIFY, Msg, fake_oak


@pytest.fixture
def oak():
    return fake_oak()


def plane_pair(disparity_px: int, size=(400, 640), seed=3):
    """A rectified pair of a textured fronto-parallel plane (in the rectified frame) at one disparity."""
    rng = np.random.default_rng(seed)
    h, w = size
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (h, w + disparity_px)).astype(np.float32), (0, 0), 1.5)
    tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    left = tex[:, :w]                                  # left(x) = right(x - d)
    right = tex[:, disparity_px:]
    return np.ascontiguousarray(left), np.ascontiguousarray(right)


def test_our_matcher_on_the_rectified_pair_gives_the_plane_in_metres(oak):
    # f = 400 px at 640x400, B = 0.075 m: a plane 0.6 m away is 50 px of disparity.
    oak.rectified_pair = plane_pair(50)
    opts = OakStereoOptions(source="matcher", scale=0.5, min_depth_m=0.4, max_depth_m=1.0)
    with OakStereoDepth(rectified=True, dai=oak.dai) as stereo:
        scan = oak_range_scan(stereo, options=opts)
    assert scan.camera.shape == (200, 320)
    assert scan.valid.mean() > 0.7
    # The points are in the rectified left frame; the pose turns them into the left camera's.
    rect_z = scan.points[scan.valid][:, 2]
    assert np.median(rect_z) == pytest.approx(0.6, rel=0.01)
    assert np.percentile(np.abs(rect_z - 0.6), 90) < 0.004
    pts = scan.points[scan.valid] @ scan.turntable_from_camera[:3, :3].T + scan.turntable_from_camera[:3, 3]
    normal = RECTIFY.T @ [0.0, 0.0, 1.0]                         # the plane's normal in the left camera
    assert np.median(pts @ normal) == pytest.approx(0.6, rel=0.01)
    assert np.percentile(np.abs(pts @ normal - 0.6), 90) < 0.004      # the pose's rotation is R1^T, not R1


def test_the_device_depth_source(oak):
    def depth_message(size, kind):
        mm = np.full((48, 64), 800, np.uint16)
        return Msg(mm, time.monotonic(), 0.01, 400, 5)

    with OakStereoDepth(width=64, height=48, dai=oak.dai) as stereo:
        oak.next_message = depth_message
        scan = oak_range_scan(stereo, options=OakStereoOptions(source="device"))
    assert scan.camera.shape == (48, 64)
    assert np.nanmedian(scan.depth) == pytest.approx(0.8)


def test_depth_range_and_bad_options(oak):
    oak.rectified_pair = plane_pair(50)
    with OakStereoDepth(rectified=True, dai=oak.dai) as stereo:
        rect = stereo.capture_rectified().rectification
    assert disparity_range(rect, 0.4, 1.0) == (29, 77)           # f B / z = 30 / z px, with margins
    with pytest.raises(ScannerError, match="no disparity"):
        disparity_range(rect, 0.01, 0.02)
    with pytest.raises(ScannerError, match="range source"):
        OakStereoOptions(source="usb")
    with pytest.raises(ScannerError, match="min_depth_m < max_depth_m"):
        OakStereoOptions(min_depth_m=1.0, max_depth_m=0.5)
    with pytest.raises(ScannerError, match="rectified frames are 32x32"):
        rectified_pair_scan(np.zeros((32, 32), np.uint8), np.zeros((32, 32), np.uint8), rect)


@pytest.mark.hardware
def test_real_oak_rectified_pair_scan():
    dai = pytest.importorskip("depthai")
    if not dai.Device.getAllAvailableDevices():
        pytest.skip("no OAK device connected")
    with OakStereoDepth(rectified=True, dot_projector=0.5) as stereo:
        scan = oak_range_scan(stereo, options=OakStereoOptions(source="matcher", scale=0.5))
        device = oak_range_scan(stereo, options=OakStereoOptions(source="device"))
    assert scan.valid.mean() > 0.2 and device.valid.mean() > 0.2
    # Both see the same scene: their median depths agree within 10% (a scene 0.2..2 m away).
    assert np.nanmedian(scan.depth) == pytest.approx(np.nanmedian(device.depth), rel=0.1)
