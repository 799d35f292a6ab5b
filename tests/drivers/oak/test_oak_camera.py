"""The OAK backend against a fake depthai module that records the pipeline and the controls sent."""

import subprocess
import sys
import time

import numpy as np
import pytest

from calibration.rig_calibration import RigCalibration
from drivers.errors import DeviceError, DeviceTimeoutError
from drivers.oak.camera import OakCamera
from drivers.oak.depth import OakStereoDepth
from tests.drivers.oak.fake_dai import RECTIFY, RIGHT_FROM_LEFT, ImgType, LensModel, Msg, Socket, fake_oak, make_dai
from tests.paths import ROOT


@pytest.fixture
def oak():
    return fake_oak()


def test_pipeline_controls_and_ir_for_a_mono_camera(oak):
    cam = OakCamera(socket="CAM_B", width=640, height=400, fps=20, exposure_s=0.008, iso=400,
                    dot_projector=0.6, dai=oak.dai)
    with cam:
        (node,) = oak.nodes
        assert node.socket == Socket.CAM_B and node.outputs == [((640, 400), ImgType.GRAY8, 20.0)]
        assert oak.controls[-1] == (8000, 400)
        assert ("dot", 0.6) in oak.ir_calls and ("flood", 0.0) in oak.ir_calls
        cam.set_ir(flood_light=0.25)
        assert oak.ir_calls[-1] == ("flood", 0.25)
        assert not cam.colour and cam.resolution == (640, 400)
    assert oak.closed and not oak.running
    assert oak.ir_calls[-2:] == [("dot", 0.0), ("flood", 0.0)]        # emitters off on close


def test_capture_skips_stale_frames_and_frames_with_old_settings(oak):
    with OakCamera(exposure_s=0.008, iso=400, dai=oak.dai) as cam:
        oak.stale = [Msg(np.zeros((400, 640), np.uint8), time.monotonic() - 1.0, 0.008, 400, 999)]
        t0 = time.monotonic()
        f = cam.capture()
        assert f.timestamp_s >= t0 and f.sequence == 0          # counts returned frames, not the device's
        assert (f.exposure_s, f.gain) == (pytest.approx(0.008), 4.0)
        cam.exposure_s = 0.002                          # the device applies it two frames later
        seq = oak.seq
        g = cam.capture()
        assert g.exposure_s == pytest.approx(0.002) and oak.seq >= seq + 2   # frames with old settings skipped
        assert g.sequence == f.sequence + 1
        assert g.image.shape == (400, 640) and g.image.dtype == np.uint8
        h = cam.capture()
        assert h.sequence == g.sequence + 1 and h.timestamp_s > g.timestamp_s


def test_settings_the_sensor_does_not_take_are_reported(oak):
    with OakCamera(exposure_s=0.008, iso=400, dai=oak.dai) as cam:
        assert cam.capture().gain == 4.0
        cam.gain = 2.0
        oak.pending.clear()                                  # the device ignores the new ISO
        with pytest.raises(DeviceTimeoutError, match="ISO 400, not the requested 0.008 s and ISO 200"):
            cam.capture(timeout_s=0.05)


def test_colour_camera_gives_rgb(oak):
    with OakCamera(socket="CAM_A", width=64, height=48, dai=oak.dai) as cam:
        img = cam.capture().image
    assert cam.colour and img.shape == (48, 64, 3)
    assert (img[0, 0, 0], img[0, 0, 2]) == (10, 250)


def test_factory_calibration_with_the_stereo_pair(oak):
    with OakCamera(socket="CAM_B", width=640, height=400, dai=oak.dai) as cam:
        calib = cam.factory_calibration()
    np.testing.assert_allclose(calib.camera.K, [[400, 0, 320], [0, 400, 200], [0, 0, 1]])
    assert calib.camera.dist.size == 8 and calib.camera.dist[0] == -0.1
    np.testing.assert_allclose(calib.stereo.right_from_camera, RIGHT_FROM_LEFT)
    assert calib.stereo.right.width == 640 and calib.source == "factory"
    again = RigCalibration.from_dict(calib.to_dict())
    np.testing.assert_allclose(again.stereo.right_from_camera, RIGHT_FROM_LEFT)


def test_colour_camera_calibration_has_no_stereo_pair(oak):
    with OakCamera(socket="CAM_A", width=1280, height=800, dai=oak.dai) as cam:
        calib = cam.factory_calibration()
    assert calib.stereo is None and calib.camera.K[0, 0] == 800


def test_fisheye_lens_is_refused(oak):
    oak.lens = LensModel.Fisheye
    with OakCamera(dai=oak.dai) as cam, pytest.raises(DeviceError, match="lens model"):
        cam.factory_calibration()


def test_no_oak_connected():
    with pytest.raises(DeviceError, match="no OAK device found"):
        OakCamera(dai=make_dai([])).open()


def test_unknown_device_id_lists_the_connected_ones(oak):
    with pytest.raises(DeviceError, match="OAK 'nope' not found; connected: 14442C10D13EABCE00"):
        OakCamera("nope", dai=oak.dai).open()


def test_ir_asked_of_an_oak_without_emitters(oak):
    oak.ir = False
    with pytest.raises(DeviceError, match="no IR dot projector"):
        OakCamera(dot_projector=0.5, dai=oak.dai).open()
    assert oak.closed


def test_disconnect_and_timeout(oak):
    with OakCamera(dai=oak.dai) as cam:
        cam.capture()
        oak.last = time.monotonic() + 10                       # the device stops sending frames
        with pytest.raises(DeviceTimeoutError, match="no fresh frame within 0.02 s"):
            cam.capture(timeout_s=0.02)
        oak.running = False                                    # the pipeline died: unplugged
        with pytest.raises(DeviceError, match="stopped.*reconnect.*resume"):
            cam.capture()


def test_stereo_depth_in_metres_aligned_to_the_colour_camera(oak):
    def depth_message(size, kind):
        mm = np.zeros((48, 64), np.uint16)
        mm[10:20, 10:30] = 750
        return Msg(mm, time.monotonic(), 0.01, 400, 5)

    with OakStereoDepth(width=64, height=48, dot_projector=0.8, dai=oak.dai) as depth:
        oak.next_message = depth_message
        frame = depth.capture_depth()
        stereo = oak.nodes[-1]
    assert stereo.settings["setDepthAlign"] == (Socket.CAM_A,)
    assert stereo.settings["setOutputSize"] == (64, 48)
    assert [n.socket for n in oak.nodes[:2]] == [Socket.CAM_B, Socket.CAM_C]
    assert oak.nodes[0].outputs == [("full", None, 15.0)]
    assert ("dot", 0.8) in oak.ir_calls
    assert frame.depth_m.dtype == np.float32 and frame.depth_m[15, 15] == pytest.approx(0.75)
    assert np.isnan(frame.depth_m[0, 0]) and np.isfinite(frame.depth_m).sum() == 200
    assert frame.model.shape == (48, 64) and not np.any(frame.model.dist)
    np.testing.assert_allclose(frame.model.K[0], [40, 0, 64 / 1280 * 640])


def test_importing_the_module_does_not_import_depthai():
    code = "import sys, drivers.oak.camera, drivers.oak.depth, drivers.discovery; sys.exit('depthai' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], check=False, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr


@pytest.mark.hardware
def test_real_oak_frame_and_calibration():
    dai = pytest.importorskip("depthai")
    if not dai.Device.getAllAvailableDevices():
        pytest.skip("no OAK device connected")
    with OakCamera(socket="CAM_B", width=640, height=400) as cam:
        f = cam.capture()
        calib = cam.factory_calibration()
    assert f.image.shape == (400, 640)
    assert calib.camera.width == 640 and calib.stereo is not None
    assert 0.03 < abs(calib.stereo.right_from_camera[0, 3]) < 0.2      # OAK baselines are 4..15 cm


def test_rectified_pair_of_one_stereo_frame_and_its_rectification(oak):
    left, right = np.full((400, 640), 10, np.uint8), np.full((400, 640), 20, np.uint8)
    oak.rectified_pair = (left, right)
    oak.rectified_seq["right"] = 1                   # the right view of frame 0 was dropped
    oak.rectified_stale = [Msg(left, time.monotonic() - 1.0, 0.01, 400, 0)]
    with OakStereoDepth(rectified=True, dai=oak.dai) as stereo:
        pair = stereo.capture_rectified()
    assert pair.sequence == 1 and pair.left[0, 0] == 10 and pair.right[0, 0] == 20
    rect = pair.rectification
    assert rect.size == (640, 400)
    # depthai rectifies both views into the right camera's intrinsics, with the factory rotations.
    np.testing.assert_allclose(rect.P1[:3, :3], [[400, 0, 320], [0, 400, 200], [0, 0, 1]])
    assert rect.baseline_m == pytest.approx(0.075) and rect.focal_px == 400
    np.testing.assert_allclose(rect.camera_from_rectified()[:3, :3], RECTIFY.T)


def test_rectified_pair_needs_the_rectified_outputs(oak):
    with OakStereoDepth(dai=oak.dai) as stereo, pytest.raises(DeviceError, match="rectified=True"):
        stereo.capture_rectified()
