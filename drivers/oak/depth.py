"""The OAK's on-device stereo depth as a range source (depthai v3 StereoDepth node), and the
rectified mono pair it matched, for matching on the host instead.

Drivers return arrays and a camera model, not range scans: the scanner side
turns a :class:`DepthFrame` into a range scan (``scanner.geometry.depth_scan.depth_to_range_scan``),
and a :class:`RectifiedPair` into one with its own matcher (``scanner.views.oak_stereo``).
See :mod:`drivers.oak.camera` for the device handling shared with the camera backend.

The rectified pair comes from StereoDepth's ``rectifiedLeft`` / ``rectifiedRight``
outputs. depthai rectifies both mono images with the factory calibration's
rectifying rotations (``getStereoLeftRectificationRotation`` /
``getStereoRightRectificationRotation``) into the *right* camera's intrinsics
(the homography ``M_right R1 M_left^-1`` of Luxonis' calibration reader), so
:meth:`OakStereoDepth.rectification` rebuilds that geometry from the same
calibration at the frames' size; depth is ``f B / d`` with the baseline of
``getCameraExtrinsics(left, right)``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from calibration.camera_model import CameraModel
from calibration.stereo import Rectification, rectification_of
from drivers.device import Device
from drivers.errors import DeviceError
from drivers.oak.camera import (
    camera_model_from,
    import_depthai,
    open_oak,
    set_ir,
    shut_down,
    wait_messages,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class DepthFrame:
    """A depth image: ``depth_m`` (H, W) float32 in metres along the camera's z axis, NaN where unknown.

    ``model`` is the pinhole model of the camera the depth is aligned to.
    """

    depth_m: np.ndarray
    timestamp_s: float
    sequence: int
    model: CameraModel


@dataclass(frozen=True, eq=False)
class RectifiedPair:
    """One frame pair of the OAK's rectified mono cameras (left, right: (H, W) uint8, rectified on the
    device), of one stereo frame (same device sequence number), with the rectification they follow."""

    left: np.ndarray
    right: np.ndarray
    timestamp_s: float
    sequence: int
    rectification: Rectification


class _Tagged:
    """Several output queues polled as one, in turn (so a busy one cannot starve the others):
    ``tryGet`` gives ``(name, message)`` or None."""

    def __init__(self, **queues) -> None:
        self.queues = list(queues.items())
        self.next = 0

    def tryGet(self):
        n = len(self.queues)
        for k in range(n):
            name, queue = self.queues[(self.next + k) % n]
            msg = queue.tryGet()
            if msg is not None:
                self.next = (self.next + k + 1) % n
                return name, msg
        return None


class OakStereoDepth(Device):
    """The OAK's on-device stereo depth as a range source, aligned to the colour camera (CAM_A).

    The two mono cameras (CAM_B, CAM_C) feed depthai's StereoDepth node,
    whose depth is re-projected into CAM_A at ``width`` x ``height``. Luxonis
    documents that this alignment uses the undistorted pinhole view of CAM_A,
    so :attr:`model` has CAM_A's factory intrinsics and no distortion (a
    colour image to pair with it must be undistorted, e.g. ``requestOutput(...,
    enableUndistortion=True)``). Each :class:`DepthFrame` is a range image the
    scanner side can turn into a range scan with ``model``.

    Parameters
    ----------
    device_id : str, optional
        The OAK's device id; the first one found when omitted.
    width, height : int
        Size of the depth image (in CAM_A's view).
    fps : float
        Frame rate of the mono cameras.
    dot_projector, flood_light : float
        IR emitter intensities 0..1 (OAK-D Pro); the dot pattern gives
        texture to plain surfaces, which stereo matching needs.
    rectified : bool
        Also stream the rectified mono pair (:meth:`capture_rectified`), for the host's matcher.
    dai : module, optional
        The depthai module (tests pass a fake).
    """

    def __init__(self, device_id: str | None = None, *, width: int = 640, height: int = 400, fps: float = 15.0,
                 dot_projector: float = 0.5, flood_light: float = 0.0, rectified: bool = False, dai=None,
                 name: str | None = None) -> None:
        super().__init__(name or f"OAK {device_id or '(first found)'} stereo depth")
        self.device_id = device_id
        self._size, self._fps = (int(width), int(height)), float(fps)
        self._ir = {"dot_projector": float(dot_projector), "flood_light": float(flood_light)}
        self._dai = dai
        self._device = self._pipeline = self._queue = self._rectified = self._calibration = None
        self._want_rectified = bool(rectified)
        self._rectifications: dict[tuple[int, int], Rectification] = {}
        self.model: CameraModel | None = None

    def _open(self) -> None:
        dai = self._dai or import_depthai()
        device = open_oak(dai, self.device_id)
        try:
            self._calibration = device.readCalibration()
            self.model = camera_model_from(self._calibration, dai, dai.CameraBoardSocket.CAM_A, self._size,
                                           undistorted=True)
            pipeline = dai.Pipeline(device)
            left = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_B)
            right = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_C)
            stereo = pipeline.create(dai.node.StereoDepth).build(
                left.requestFullResolutionOutput(fps=self._fps), right.requestFullResolutionOutput(fps=self._fps),
                dai.node.StereoDepth.PresetMode.DEFAULT)
            stereo.setLeftRightCheck(True)
            stereo.setSubpixel(True)
            stereo.setDepthAlign(dai.CameraBoardSocket.CAM_A)
            stereo.setOutputSize(*self._size)
            self._queue = stereo.depth.createOutputQueue(maxSize=4, blocking=False)
            if self._want_rectified:
                self._rectified = _Tagged(left=stereo.rectifiedLeft.createOutputQueue(maxSize=4, blocking=False),
                                          right=stereo.rectifiedRight.createOutputQueue(maxSize=4, blocking=False))
            pipeline.start()
            self._device, self._pipeline = device, pipeline
            set_ir(device, **self._ir)
        except BaseException:
            self._device = self._pipeline = None
            device.close()
            raise

    def _close(self) -> None:
        if self._device is not None:
            shut_down(self._device, self._pipeline)
        self._device = self._pipeline = self._queue = self._rectified = None

    def capture_depth(self, *, timeout_s: float = 5.0) -> DepthFrame:
        """One depth frame computed from images exposed after this call started."""
        self._require_open()
        t_call = time.monotonic()
        for msg in wait_messages(self._dai or import_depthai(), self._queue, self._pipeline, self.name,
                                 timeout_s):
            if msg.getTimestamp().total_seconds() >= t_call:
                break
        mm = np.asarray(msg.getFrame(), dtype=np.float32)
        depth = np.where(mm > 0, mm / 1000.0, np.nan).astype(np.float32)
        if depth.shape != self.model.shape:
            raise DeviceError(f"{self.name}: depth is {depth.shape[1]}x{depth.shape[0]}, expected "
                              f"{self.model.width}x{self.model.height}; choose a size the device supports")
        return DepthFrame(depth, msg.getTimestamp().total_seconds(), int(msg.getSequenceNum()), self.model)

    def capture_rectified(self, *, timeout_s: float = 5.0) -> RectifiedPair:
        """The rectified mono pair of one stereo frame exposed after this call started (needs ``rectified=True``)."""
        self._require_open()
        if self._rectified is None:
            raise DeviceError(f"{self.name} was opened without the rectified pair; open it with rectified=True")
        t_call = time.monotonic()
        seen: dict[str, dict[int, object]] = {"left": {}, "right": {}}
        for side, msg in wait_messages(self._dai or import_depthai(), self._rectified, self._pipeline, self.name,
                                       timeout_s):
            if msg.getTimestamp().total_seconds() < t_call:
                continue
            seq = int(msg.getSequenceNum())
            seen[side][seq] = msg
            other = seen["right" if side == "left" else "left"].get(seq)
            if other is not None:
                left, right = (msg, other) if side == "left" else (other, msg)
                break
        a, b = (np.ascontiguousarray(np.asarray(m.getFrame(), dtype=np.uint8)) for m in (left, right))
        if a.shape != b.shape or a.ndim != 2:
            raise DeviceError(f"{self.name}: rectified frames of shapes {a.shape} and {b.shape}; expected one "
                              f"grey size")
        return RectifiedPair(a, b, left.getTimestamp().total_seconds(), seq, self.rectification((a.shape[1], a.shape[0])))

    def rectification(self, size: tuple[int, int]) -> Rectification:
        """The on-device rectification of the stereo pair for frames of ``size`` ``(width, height)``, from
        the factory calibration (see the module's docstring)."""
        self._require_open()
        size = (int(size[0]), int(size[1]))
        if size not in self._rectifications:
            dai = self._dai or import_depthai()
            calib = self._calibration
            left, right = calib.getStereoLeftCameraId(), calib.getStereoRightCameraId()
            ml, mr = camera_model_from(calib, dai, left, size), camera_model_from(calib, dai, right, size)
            r1 = np.array(calib.getStereoLeftRectificationRotation(), dtype=float)
            r2 = np.array(calib.getStereoRightRectificationRotation(), dtype=float)
            right_from_left = np.array(calib.getCameraExtrinsics(left, right, False, dai.LengthUnit.METER), dtype=float)
            baseline = float(np.linalg.norm(right_from_left[:3, 3]))
            self._rectifications[size] = rectification_of(ml, mr, r1, r2, mr.K, baseline)
        return self._rectifications[size]
