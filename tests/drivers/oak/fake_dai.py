"""A fake ``depthai`` module: a device that records the pipeline and the controls sent, and serves frames."""

import enum
import time
from datetime import timedelta
from types import SimpleNamespace

import numpy as np

Socket = enum.Enum("CameraBoardSocket", "CAM_A CAM_B CAM_C")
SensorType = enum.Enum("CameraSensorType", "COLOR MONO")
LensModel = enum.Enum("CameraModel", "Perspective Fisheye")
Unit = enum.Enum("LengthUnit", "METER CENTIMETER")
ImgType = enum.Enum("Type", "RGB888i GRAY8 RAW16")
K_FULL = np.array([[800.0, 0, 640], [0, 800, 400], [0, 0, 1]])            # at the calibration size 1280x800
RIGHT_FROM_LEFT = np.array([[1, 0, 0, -0.075], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
_A = np.deg2rad(2.0)
RECTIFY = np.array([[np.cos(_A), 0, np.sin(_A)], [0, 1, 0], [-np.sin(_A), 0, np.cos(_A)]])   # both cameras' R1, R2


class Msg:
    def __init__(self, image, start_s, exposure_s, iso, seq):
        self.image, self.start_s, self.exposure_s, self.iso, self.seq = image, start_s, exposure_s, iso, seq

    def getTimestamp(self, offset=None):
        return timedelta(seconds=self.start_s)

    def getExposureTime(self):
        return timedelta(seconds=self.exposure_s)

    def getSensitivity(self):
        return self.iso

    def getSequenceNum(self):
        return self.seq

    def getFrame(self):
        return self.image

    def getCvFrame(self):
        return self.image[..., ::-1] if self.image.ndim == 3 else self.image   # RGB888i -> BGR


class FakeOak:
    """The device: a frame source whose exposure follows the controls two frames after they are sent."""

    def __init__(self, dai, device_id="14442C10D13EABCE00", ir=True, lens=LensModel.Perspective):
        self.dai, self.id, self.ir, self.lens = dai, device_id, ir, lens
        self.ir_calls, self.controls, self.closed, self.running = [], [], False, False
        self.pending = []                      # (applies_at_seq, exposure_s, iso)
        self.exposure_s, self.iso, self.seq, self.last = 0.03, 800, 0, 0.0
        self.stale = []
        self.nodes = []
        self.rectified_pair = None                     # (left, right) served by StereoDepth's rectified outputs
        self.rectified_seq = {"left": 0, "right": 0}
        self.rectified_stale = []

    # Device API
    def getDeviceId(self):
        return self.id

    def getConnectedCameraFeatures(self):
        return [SimpleNamespace(socket=Socket.CAM_A, supportedTypes=[SensorType.COLOR]),
                SimpleNamespace(socket=Socket.CAM_B, supportedTypes=[SensorType.MONO]),
                SimpleNamespace(socket=Socket.CAM_C, supportedTypes=[SensorType.MONO])]

    def getIrDrivers(self):
        return [("LM3644", 2, 0x63)] if self.ir else []

    def setIrLaserDotProjectorIntensity(self, v, mask=-1):
        self.ir_calls.append(("dot", v))
        return True

    def setIrFloodLightIntensity(self, v, mask=-1):
        self.ir_calls.append(("flood", v))
        return True

    def readCalibration(self):
        return FakeCalibration(self.lens)

    def close(self):
        self.closed = True

    # Frame sources
    def next_rectified(self, side):
        """StereoDepth's rectifiedLeft / rectifiedRight: one message of one stereo frame per call."""
        if side == "left" and self.rectified_stale:
            return self.rectified_stale.pop(0)
        if self.rectified_pair is None:
            return None
        seq = self.rectified_seq[side]
        self.rectified_seq[side] += 1
        return Msg(self.rectified_pair[side == "right"], time.monotonic(), 0.01, 400, seq)

    def next_message(self, size, kind):
        if self.stale:
            return self.stale.pop(0)
        now = time.monotonic()
        if now - self.last < 0.002:
            return None
        self.last = now
        for p in [p for p in self.pending if p[0] <= self.seq]:
            self.exposure_s, self.iso = p[1], p[2]
            self.pending.remove(p)
        w, h = size
        img = np.full((h, w, 3) if kind == ImgType.RGB888i else (h, w), self.seq % 256, np.uint8)
        if img.ndim == 3:
            img[..., 0], img[..., 2] = 10, 250                  # R and B differ, to check the channel order
        msg = Msg(img, now, self.exposure_s, self.iso, self.seq)
        self.seq += 1
        return msg


class FakeCalibration:
    def __init__(self, lens):
        self.lens = lens
        self.calls = []

    def getDistortionModel(self, socket):
        return self.lens

    def getCameraIntrinsics(self, socket, w, h):
        s = w / 1280.0
        return (K_FULL * [[s], [s], [1]]).tolist()

    def getDistortionCoefficients(self, socket):
        return [-0.1, 0.02, 0.001, -0.001, 0.0, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0]

    def getStereoLeftCameraId(self):
        return Socket.CAM_B

    def getStereoRightCameraId(self):
        return Socket.CAM_C

    def getStereoLeftRectificationRotation(self):
        return RECTIFY.tolist()

    def getStereoRightRectificationRotation(self):
        return RECTIFY.tolist()

    def getCameraExtrinsics(self, src, dst, use_spec=False, unit=Unit.CENTIMETER):
        assert unit == Unit.METER
        m = RIGHT_FROM_LEFT if (src, dst) == (Socket.CAM_B, Socket.CAM_C) else np.linalg.inv(RIGHT_FROM_LEFT)
        return m.tolist()


def make_dai(devices):
    """A fake ``depthai`` module over ``devices`` (FakeOak objects, filled in by the caller)."""
    dai = SimpleNamespace(CameraBoardSocket=Socket, CameraSensorType=SensorType, CameraModel=LensModel,
                          LengthUnit=Unit, ImgFrame=SimpleNamespace(Type=ImgType),
                          CameraExposureOffset=SimpleNamespace(START=0))
    info = lambda d: SimpleNamespace(getDeviceId=lambda: d.id, name="1.1", device=d)

    class Device:
        @staticmethod
        def getAllAvailableDevices():
            return [info(d) for d in devices]

        def __new__(cls, device_info):
            return device_info.device

    class CameraControl:
        def setManualExposure(self, us, iso):
            self.manual = (us, iso)
            return self

    class Output:
        def __init__(self, oak, size, kind):
            self.oak, self.size, self.kind = oak, size, kind

        def createOutputQueue(self, maxSize=16, blocking=False):
            self.queue = SimpleNamespace(tryGet=lambda: self.oak.next_message(self.size, self.kind)
                                         if self.oak.running else None, maxSize=maxSize)
            return self.queue

    class RectifiedOutput:
        def __init__(self, oak, side):
            self.oak, self.side = oak, side

        def createOutputQueue(self, maxSize=16, blocking=False):
            return SimpleNamespace(tryGet=lambda: self.oak.next_rectified(self.side) if self.oak.running else None)

    class InputQueue:
        def __init__(self, oak):
            self.oak = oak

        def send(self, ctrl):
            self.oak.controls.append(ctrl.manual)
            self.oak.pending.append((self.oak.seq + 2, ctrl.manual[0] / 1e6, ctrl.manual[1]))

    class CameraNode:
        def __init__(self, oak):
            self.oak, self.outputs = oak, []
            self.inputControl = SimpleNamespace(createInputQueue=lambda: InputQueue(oak))

        def build(self, socket):
            self.socket = socket
            return self

        def requestOutput(self, size, kind, fps=None):
            self.outputs.append((tuple(size), kind, fps))
            return Output(self.oak, size, kind)

        def requestFullResolutionOutput(self, type=None, fps=None):
            self.outputs.append(("full", type, fps))
            return Output(self.oak, (1280, 800), ImgType.GRAY8)

    class StereoNode:
        PresetMode = SimpleNamespace(DEFAULT="default")

        def __init__(self, oak):
            self.oak, self.settings = oak, {}

        def build(self, left, right, preset):
            self.inputs = (left, right, preset)
            return self

        def __getattr__(self, name):                   # setLeftRightCheck, setDepthAlign, ... recorded
            if name.startswith("set"):
                return lambda *a: self.settings.__setitem__(name, a)
            raise AttributeError(name)

    class Pipeline:
        def __init__(self, device):
            self.oak = device

        def create(self, kind):
            node = kind(self.oak)
            self.oak.nodes.append(node)
            if kind is StereoNode:
                node.depth = Output(self.oak, None, ImgType.RAW16)
                node.rectifiedLeft, node.rectifiedRight = RectifiedOutput(self.oak, "left"), \
                    RectifiedOutput(self.oak, "right")
            return node

        def start(self):
            self.oak.running = True

        def stop(self):
            self.oak.running = False

        def isRunning(self):
            return self.oak.running

    dai.Device, dai.CameraControl, dai.Pipeline = Device, CameraControl, Pipeline
    dai.node = SimpleNamespace(Camera=CameraNode, StereoDepth=StereoNode)
    return dai


def fake_oak() -> FakeOak:
    """One fake OAK, the only device of its own fake depthai module (``oak.dai``)."""
    devices = []
    dai = make_dai(devices)
    devices.append(FakeOak(dai))
    return devices[0]
