"""Luxonis OAK cameras through depthai v3: frames, factory calibration, IR emitters, stereo depth.

depthai is imported only when a device opens (``import drivers`` never needs
it); every class takes a ``dai`` module object so tests run against a fake.
The v3 calls used: ``Device.getAllAvailableDevices``, ``Device(DeviceInfo)``,
``Pipeline(device)``, ``pipeline.create(node.Camera).build(socket)``,
``requestOutput(size, type, fps=)``, ``createOutputQueue`` /
``inputControl.createInputQueue``, ``CameraControl.setManualExposure(us, iso)``,
``setIrLaserDotProjectorIntensity`` / ``setIrFloodLightIntensity`` (0..1 of
the driver's maximum: 1200 mA for the dot projector, 1500 mA for the flood
light on OAK-D Pro), ``readCalibration()`` and ``node.StereoDepth``.

Fresh frames: a frame is returned only when its exposure started after the
call started (``getTimestamp(CameraExposureOffset.START)`` is on the host's
steady clock, i.e. ``time.monotonic()``) and it was exposed with the current
settings (``getExposureTime``/``getSensitivity`` match, within 5 %).
``Frame.sequence`` counts the frames returned (as the ``Camera`` contract
says: consecutive captures differ by one); the sensor streams continuously,
so its own counter, which runs on between captures, is only logged.

One pipeline owns a device at a time: use either :class:`OakCamera` or
:class:`drivers.oak.depth.OakStereoDepth` on an OAK, not both at once.
"""

from __future__ import annotations

import logging
import os
import time

import numpy as np

from calibration.camera_model import CameraModel
from calibration.rig_calibration import RigCalibration, StereoPair
from drivers.camera import Camera
from drivers.errors import DeviceError, DeviceTimeoutError
from drivers.frame import Frame

log = logging.getLogger(__name__)

SOCKETS = ("CAM_A", "CAM_B", "CAM_C")


INSTALL_HINT = "pip install 'depthai>=3,<4'"


def import_depthai():
    """depthai 3, or a :class:`DeviceError` saying how to install it (missing, broken, or the v2 API)."""
    os.environ.setdefault("DEPTHAI_LEVEL", "warn")
    try:
        import depthai
    except Exception as e:  # noqa: BLE001 - a broken native library raises more than ImportError
        raise DeviceError(f"the OAK backend needs depthai 3, which cannot be imported ({e}); "
                          f"{INSTALL_HINT}") from None
    version = str(getattr(depthai, "__version__", "0"))
    try:
        major = int(version.split(".", 1)[0])
    except ValueError:
        major = 0
    if major != 3:
        raise DeviceError(f"the OAK backend uses the depthai 3 API, but depthai {version} is installed; "
                          f"{INSTALL_HINT}")
    return depthai


def open_oak(dai, device_id: str | None):
    """The ``dai.Device`` with ``device_id`` (any when None), or a clear :class:`DeviceError`."""
    infos = list(dai.Device.getAllAvailableDevices())
    if not infos:
        raise DeviceError("no OAK device found: connect it (a USB3 cable into a USB3 port), check the udev "
                          "rules on Linux, and see 'scanner devices'")
    if device_id is not None:
        match = [i for i in infos if device_id in (i.getDeviceId(), getattr(i, "name", None))]
        if not match:
            ids = ", ".join(i.getDeviceId() for i in infos)
            raise DeviceError(f"OAK {device_id!r} not found; connected: {ids}")
        infos = match
    try:
        return dai.Device(infos[0])
    except RuntimeError as e:
        raise DeviceError(f"cannot open OAK {infos[0].getDeviceId()} ({e}); is it used by another "
                          f"program? Unplug and replug it, then try again") from None


def set_ir(device, *, dot_projector: float, flood_light: float) -> None:
    """Set the IR dot projector and flood light (0..1); an OAK without them raises when asked for light."""
    for what, value, setter in (("dot projector", dot_projector, device.setIrLaserDotProjectorIntensity),
                                ("flood light", flood_light, device.setIrFloodLightIntensity)):
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"IR {what} intensity must be in [0, 1], got {value}")
        if value > 0 and not device.getIrDrivers():
            raise DeviceError(f"this OAK has no IR {what} (only the Pro models do); set its intensity to 0")
        if (value > 0 or device.getIrDrivers()) and not setter(float(value)):
            raise DeviceError(f"the OAK refused IR {what} intensity {value:g}; check the model and "
                                  f"firmware, or set it to 0")


def shut_down(device, pipeline) -> None:
    """Switch the IR emitters off, stop the pipeline and close the device (even if one step fails)."""
    try:
        set_ir(device, dot_projector=0.0, flood_light=0.0)
        pipeline.stop()
    finally:
        device.close()


def wait_messages(dai, queue, pipeline, name: str, timeout_s: float):
    """Messages from ``queue`` (polled) until the deadline; a stopped pipeline means a lost device."""
    lost = (RuntimeError, getattr(getattr(dai, "MessageQueue", None), "QueueException", RuntimeError))
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            msg = queue.tryGet()
        except lost:
            msg, running = None, False
        else:
            running = pipeline.isRunning()
        if msg is not None:
            yield msg
            continue
        if not running:
            raise DeviceError(f"{name} stopped (disconnected?); reconnect it, then run the same command "
                              f"again to resume")
        time.sleep(0.001)
    raise DeviceTimeoutError(f"{name}: no fresh frame within {timeout_s:g} s; check the USB connection "
                             f"and the exposure, or raise the timeout")


class OakCamera(Camera):
    """One sensor of an OAK as a :class:`Camera` (grey for mono sensors, RGB for colour ones).

    Parameters
    ----------
    device_id : str, optional
        The OAK's device id (see ``scanner devices``); the first one found when omitted.
    socket : {"CAM_A", "CAM_B", "CAM_C"}
        CAM_A is the colour camera of an OAK-D, CAM_B / CAM_C the left / right mono cameras.
    width, height, fps : output size and frame rate requested from the device.
    exposure_s : float
        Manual exposure (the sensor's limit is about one frame period).
    iso : int
        Sensitivity, 100..1600; ``gain`` is ``iso / 100``.
    dot_projector, flood_light : float
        IR emitter intensities 0..1 (OAK-D Pro only; 0 is off).
    dai : module, optional
        The depthai module (tests pass a fake).
    """

    exposure_range_s = (2e-5, 0.033)
    gain_range = (1.0, 16.0)

    @staticmethod
    def check_available() -> None:
        """Raise a one-line :class:`DeviceError` saying how to install depthai 3 when it is not usable here."""
        import_depthai()

    def __init__(self, device_id: str | None = None, *, socket: str = "CAM_B", width: int = 640,
                 height: int = 400, fps: float = 30.0, exposure_s: float = 0.01, iso: int = 400,
                 dot_projector: float = 0.0, flood_light: float = 0.0, queue_size: int = 4, dai=None,
                 name: str | None = None) -> None:
        if socket not in SOCKETS:
            raise ValueError(f"socket must be one of {', '.join(SOCKETS)}, got {socket!r}")
        super().__init__(name or f"OAK {device_id or '(first found)'} {socket}", exposure_s=exposure_s,
                         gain=iso / 100.0)
        self.device_id, self.socket = device_id, socket
        self._size, self._fps, self._queue_size = (int(width), int(height)), float(fps), int(queue_size)
        self._ir = {"dot_projector": float(dot_projector), "flood_light": float(flood_light)}
        self._dai = dai
        self._device = self._pipeline = self._queue = self._control = None
        self._returned = 0
        self.colour = False

    def _open(self) -> None:
        dai = self._dai or import_depthai()
        device = open_oak(dai, self.device_id)
        try:
            socket = getattr(dai.CameraBoardSocket, self.socket)
            feats = {f.socket: f for f in device.getConnectedCameraFeatures()}
            if socket not in feats:
                raise DeviceError(f"{self.name}: this OAK has no camera on {self.socket}; it has "
                                  f"{', '.join(str(s).rsplit('.', 1)[-1] for s in feats)}")
            self.colour = dai.CameraSensorType.COLOR in list(feats[socket].supportedTypes)
            pipeline = dai.Pipeline(device)
            cam = pipeline.create(dai.node.Camera).build(socket)
            kind = dai.ImgFrame.Type.RGB888i if self.colour else dai.ImgFrame.Type.GRAY8
            out = cam.requestOutput(self._size, kind, fps=self._fps)
            self._queue = out.createOutputQueue(maxSize=self._queue_size, blocking=False)
            self._control = cam.inputControl.createInputQueue()
            pipeline.start()
            self._device, self._pipeline = device, pipeline
            set_ir(device, **self._ir)
            super()._open()                     # sends exposure and ISO
        except BaseException:
            self._device = self._pipeline = None
            device.close()
            raise

    def _close(self) -> None:
        if self._device is not None:
            shut_down(self._device, self._pipeline)
        self._device = self._pipeline = self._queue = self._control = None

    def _resolution(self) -> tuple[int, int]:
        return self._size

    def set_ir(self, *, dot_projector: float | None = None, flood_light: float | None = None) -> None:
        """Change the IR emitters (0..1); applied at once when open."""
        if dot_projector is not None:
            self._ir["dot_projector"] = float(dot_projector)
        if flood_light is not None:
            self._ir["flood_light"] = float(flood_light)
        if self._device is not None:
            set_ir(self._device, **self._ir)

    def _send_exposure(self) -> None:
        ctrl = (self._dai or import_depthai()).CameraControl()
        ctrl.setManualExposure(round(self._exposure_s * 1e6), round(self._gain * 100))
        self._control.send(ctrl)

    def _set_exposure(self, exposure_s: float) -> None:
        if self._control is not None:
            self._exposure_s = exposure_s
            self._send_exposure()

    def _set_gain(self, gain: float) -> None:
        if self._control is not None:
            self._gain = gain
            self._send_exposure()

    def _settings_match(self, msg) -> bool:
        exp_s = msg.getExposureTime().total_seconds()
        return abs(exp_s - self._exposure_s) <= 0.05 * self._exposure_s + 1e-5 and \
            abs(msg.getSensitivity() - self._gain * 100) <= 0.05 * self._gain * 100 + 1

    def _capture(self, timeout_s: float) -> Frame:
        dai = self._dai or import_depthai()
        t_call = time.monotonic()
        mismatch = None
        try:
            for msg in wait_messages(dai, self._queue, self._pipeline, self.name, timeout_s):
                start_s = msg.getTimestamp(dai.CameraExposureOffset.START).total_seconds()
                if start_s >= t_call:
                    if self._settings_match(msg):
                        break
                    mismatch = msg
        except DeviceTimeoutError:
            if mismatch is None:
                raise
            raise DeviceTimeoutError(
                f"{self.name}: frames arrive with exposure {mismatch.getExposureTime().total_seconds():g} s "
                f"and ISO {mismatch.getSensitivity()}, not the requested {self._exposure_s:g} s and ISO "
                f"{self._gain * 100:g}; the sensor may not accept these settings (exposure is limited by "
                f"the frame rate): choose others") from None
        image = np.asarray(msg.getFrame() if not self.colour else msg.getCvFrame()[..., ::-1])
        if image.ndim == 3 and image.shape[2] == 1:
            image = image[..., 0]
        log.debug("%s: device frame %d", self.name, msg.getSequenceNum())
        self._returned += 1
        return Frame(image=np.ascontiguousarray(image), timestamp_s=start_s, sequence=self._returned - 1,
                     exposure_s=msg.getExposureTime().total_seconds(), gain=msg.getSensitivity() / 100.0)

    def factory_calibration(self, *, stereo: bool = True) -> RigCalibration:
        """The OAK's factory calibration at this camera's resolution.

        ``camera`` is this sensor; when it is one of the stereo pair and
        ``stereo`` is true, ``stereo`` holds the other mono camera and
        ``right_from_camera`` (metres), read as ``getCameraExtrinsics(this, other)``.
        """
        self._require_open()
        dai = self._dai or import_depthai()
        calib = self._device.readCalibration()
        socket = getattr(dai.CameraBoardSocket, self.socket)
        model = camera_model_from(calib, dai, socket, self._size)
        pair = None
        left, right = calib.getStereoLeftCameraId(), calib.getStereoRightCameraId()
        if stereo and socket in (left, right):
            other = right if socket == left else left
            other_from_this = np.array(calib.getCameraExtrinsics(socket, other, False, dai.LengthUnit.METER),
                                       dtype=float)
            pair = StereoPair(camera_model_from(calib, dai, other, self._size), other_from_this)
        device_id = self._device.getDeviceId()
        return RigCalibration(camera=model, stereo=pair, source="factory",
                              quality={"camera": {"source": f"OAK {device_id} factory calibration",
                                                  "socket": self.socket}})


def camera_model_from(calib, dai, socket, size: tuple[int, int], *, undistorted: bool = False) -> CameraModel:
    """A :class:`CameraModel` from an OAK CalibrationHandler, scaled to ``size`` ``(width, height)``."""
    if calib.getDistortionModel(socket) != dai.CameraModel.Perspective:
        raise DeviceError(f"the OAK camera on {socket} uses a {calib.getDistortionModel(socket)} lens model, "
                          f"which this program does not support; calibrate it with 'scanner calibrate'")
    k = np.array(calib.getCameraIntrinsics(socket, size[0], size[1]), dtype=float)
    coeffs = np.asarray(calib.getDistortionCoefficients(socket), dtype=float).ravel()
    if coeffs.size > 8 and np.any(coeffs[8:]):
        log.warning("OAK %s: thin-prism/tilt distortion terms %s are ignored", socket, coeffs[8:])
    dist = np.zeros(5) if undistorted else np.pad(coeffs[:8], (0, max(0, 8 - coeffs.size)))
    return CameraModel(int(size[0]), int(size[1]), k, dist)
