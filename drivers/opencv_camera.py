"""UVC / V4L2 cameras through OpenCV's ``VideoCapture``.

OpenCV already speaks V4L2 (and DirectShow, Media Foundation, AVFoundation),
so this backend only adds what a scanner needs on top of it:

Manual exposure and gain
    On V4L2, ``CAP_PROP_AUTO_EXPOSURE`` is passed to ``V4L2_CID_EXPOSURE_AUTO``
    unchanged: 1 is manual, 3 aperture priority (some older builds expect 0.25
    and 0.75; both are tried). ``CAP_PROP_EXPOSURE`` is
    ``V4L2_CID_EXPOSURE_ABSOLUTE`` in units of 100 µs; on DirectShow / Media
    Foundation it is log2 of seconds. ``CAP_PROP_GAIN`` is the driver's raw,
    device-specific gain value. Every setting is read back; a camera that keeps
    a different value raises :class:`DeviceError` (``strict_settings=False``
    downgrades that to a warning).
Fresh frames
    Cameras queue frames (V4L2 keeps several buffers), so the first frame read
    after a pattern change may have been exposed before it. The rule: a frame
    returned by :meth:`capture` started its exposure after the call started.
    With driver timestamps on the host's monotonic clock (V4L2:
    ``CAP_PROP_POS_MSEC`` is the buffer's ``CLOCK_MONOTONIC`` stamp, for UVC
    the start of the frame), buffered frames are grabbed and discarded until
    one is stamped after the call began. Without usable timestamps the knob
    ``flush_frames`` applies: that many frames are grabbed and discarded first
    (default: the driver's buffer count + 1, or 5 when it does not say).
Sequence numbers and timestamps
    ``Frame.sequence`` counts returned frames (OpenCV does not expose the V4L2
    sequence counter); freshness is guaranteed by the rule above, not by the
    numbers. ``timestamp_s`` is the driver's stamp where it is on the host's
    monotonic clock, else ``time.monotonic()`` at retrieval minus the
    exposure. A stamp counts as fresh when ``stamp - exposure_s`` is after the
    call started, which is also right for drivers that stamp the end of a frame.
Faults
    A failed grab before the timeout means the camera is gone: a
    :class:`DeviceError` that names it and says to reconnect and resume. No
    acceptable frame within ``timeout_s`` is a :class:`DeviceTimeoutError`.
    A grab blocks for at most OpenCV's read timeout (set to ``timeout_s``
    where the backend supports ``CAP_PROP_READ_TIMEOUT_MSEC``).
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Callable

import cv2
import numpy as np

from drivers.camera import Camera
from drivers.errors import DeviceError, DeviceTimeoutError
from drivers.frame import Frame

log = logging.getLogger(__name__)

#: ``V4L2_CID_EXPOSURE_ABSOLUTE`` counts in 100 µs.
V4L2_EXPOSURE_UNIT_S = 1e-4
_CLOCK_MATCH_S = 5.0          # a new stream's first stamp this close to time.monotonic() is on the host clock


def _default_api() -> int:
    return cv2.CAP_V4L2 if sys.platform.startswith("linux") else cv2.CAP_ANY


class OpenCVCamera(Camera):
    """A UVC/V4L2 (or any OpenCV-supported) camera.

    Parameters
    ----------
    source : int or str
        Camera index (``0``) or device path (``"/dev/video2"``).
    width, height : int, optional
        Requested resolution; the camera must accept it exactly.
    exposure_s : float or None
        Manual exposure; ``None`` leaves the camera's exposure mode alone.
    gain : float or None
        Raw driver gain value; ``None`` leaves it alone.
    api : int, optional
        OpenCV backend (``cv2.CAP_V4L2`` on Linux, else ``cv2.CAP_ANY``).
    flush_frames : int, optional
        Frames discarded per capture when the driver has no usable timestamps.
    timeout_s : float
        Read timeout configured in the driver (the per-capture timeout is the
        argument of :meth:`capture`).
    grey : bool
        Return (H, W) grey images instead of (H, W, 3) RGB.
    strict_settings : bool
        Raise when the camera does not keep a setting (else log a warning).
    capture_factory : callable, optional
        ``factory(source, api)`` returning a ``cv2.VideoCapture``-like object;
        tests pass a fake.
    """

    exposure_range_s = (1e-5, 10.0)
    gain_range = (0.0, 1e4)

    def __init__(self, source: int | str = 0, *, width: int | None = None, height: int | None = None,
                 exposure_s: float | None = None, gain: float | None = None, api: int | None = None,
                 flush_frames: int | None = None, timeout_s: float = 5.0, grey: bool = False,
                 strict_settings: bool = True,
                 capture_factory: Callable[[int | str, int], object] | None = None,
                 name: str | None = None) -> None:
        super().__init__(name or f"camera {source!r}", exposure_s=0.02 if exposure_s is None else exposure_s,
                         gain=0.0 if gain is None else gain)
        if flush_frames is not None and flush_frames < 0:
            raise ValueError(f"flush_frames must be >= 0, got {flush_frames}")
        self.source = source
        self._size = (width, height)
        self._manual_exposure = exposure_s is not None
        self._manual_gain = gain is not None
        self._api = _default_api() if api is None else api
        self._flush_frames = flush_frames
        self._read_timeout_s = float(timeout_s)
        self._grey = grey
        self._strict = strict_settings
        self._factory = capture_factory or (lambda src, api_: cv2.VideoCapture(src, api_))
        self._cap = None
        self._sequence = 0
        self._host_clock = False

    # --- lifetime -----------------------------------------------------------------------------
    def _open(self) -> None:
        cap = self._factory(self.source, self._api)
        if cap is None or not cap.isOpened():
            raise DeviceError(f"cannot open {self.name}: check that it is connected and not in use by "
                              f"another program; list cameras with 'scanner devices'")
        self._cap = cap
        try:
            cap.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, self._read_timeout_s * 1000.0)
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)          # fewer stale frames where the driver allows it
            w, h = self._size
            if w is not None and h is not None:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, w)
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, h)
                got = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
                if got != (w, h):
                    raise DeviceError(f"{self.name} does not offer {w}x{h} (it gives {got[0]}x{got[1]}); "
                                      f"choose a resolution the camera lists (v4l2-ctl --list-formats-ext)")
            self._sequence = 0
            super()._open()                               # applies exposure and gain
            self._read_unmanaged_settings()
            if not cap.grab():
                raise DeviceError(f"{self.name} opened but delivers no frames; check that no other program "
                                  f"uses it, reconnect it and try again")
            ms = cap.get(cv2.CAP_PROP_POS_MSEC)
            # The first frame of a new stream is recent: a stamp close to now is on the host's clock.
            self._host_clock = bool(ms and ms > 0 and abs(ms / 1000.0 - time.monotonic()) < _CLOCK_MATCH_S)
            log.debug("%s: driver timestamps %s", self.name, "used" if self._host_clock else "not usable")
        except BaseException:
            cap.release()
            self._cap = None
            raise

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def _resolution(self) -> tuple[int, int]:
        if self._cap is not None:
            return (int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        w, h = self._size
        if w is None or h is None:
            raise DeviceError(f"{self.name}: the resolution is known once the camera is open")
        return (w, h)

    # --- settings -------------------------------------------------------------------------------
    def _backend(self) -> str:
        try:
            return str(self._cap.getBackendName()).upper()
        except Exception:  # noqa: BLE001 - fakes and some backends do not say
            return "V4L2" if self._api == cv2.CAP_V4L2 else "UNKNOWN"

    def _exposure_to_driver(self, exposure_s: float) -> float:
        if self._backend() in ("DSHOW", "MSMF"):
            return float(round(math.log2(exposure_s)))
        return exposure_s / V4L2_EXPOSURE_UNIT_S

    def _exposure_from_driver(self, value: float) -> float:
        if self._backend() in ("DSHOW", "MSMF"):
            return 2.0 ** value
        return value * V4L2_EXPOSURE_UNIT_S

    def _refused(self, what: str, wanted: str, got: str) -> None:
        msg = (f"{self.name} did not accept {what} {wanted} (reads back {got}); it may not support manual "
               f"{what} or only allow certain values: try another value, or pass strict_settings=False "
               f"to scan with what the camera does")
        if self._strict:
            raise DeviceError(msg)
        log.warning(msg)

    def _read_unmanaged_settings(self) -> None:
        """Report the camera's own exposure and gain (best effort) where this driver does not set them."""
        if not self._manual_exposure:
            value = self._exposure_from_driver(self._cap.get(cv2.CAP_PROP_EXPOSURE))
            if self.exposure_range_s[0] <= value <= self.exposure_range_s[1]:
                self._exposure_s = value
        if not self._manual_gain:
            value = self._cap.get(cv2.CAP_PROP_GAIN)
            if self.gain_range[0] <= value <= self.gain_range[1]:
                self._gain = float(value)

    def _set_exposure(self, exposure_s: float) -> None:
        if self._cap is None:
            return
        if not self._manual_exposure:
            if math.isclose(exposure_s, self._exposure_s, rel_tol=1e-6):
                return                                  # the camera's own (automatic) setting, left alone
            # Asked for another exposure (a multi-exposure scan, a calibration bracket): frames must really be
            # taken at it, so the camera leaves its automatic exposure from now on.
            log.info("%s: switching from automatic to manual exposure (%g s asked for)", self.name, exposure_s)
            self._manual_exposure = True
        cap = self._cap
        for manual in (1.0, 0.25):                        # V4L2 menu value, then the old normalised one
            cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, manual)
            if cap.get(cv2.CAP_PROP_AUTO_EXPOSURE) == manual:
                break
        else:
            self._refused("exposure mode", "manual", f"{cap.get(cv2.CAP_PROP_AUTO_EXPOSURE):g}")
        cap.set(cv2.CAP_PROP_EXPOSURE, self._exposure_to_driver(exposure_s))
        got_s = self._exposure_from_driver(cap.get(cv2.CAP_PROP_EXPOSURE))
        if not math.isclose(got_s, exposure_s, rel_tol=0.1, abs_tol=V4L2_EXPOSURE_UNIT_S):
            self._refused("exposure", f"{exposure_s:g} s", f"{got_s:g} s")

    def _set_gain(self, gain: float) -> None:
        if not self._manual_gain or self._cap is None:
            return
        self._cap.set(cv2.CAP_PROP_GAIN, gain)
        got = self._cap.get(cv2.CAP_PROP_GAIN)
        if not math.isclose(got, gain, rel_tol=0.02, abs_tol=0.5):
            self._refused("gain", f"{gain:g}", f"{got:g}")

    # --- frames ---------------------------------------------------------------------------------
    def _driver_stamp_s(self) -> float | None:
        """The last grabbed frame's driver timestamp, if it is on the host's monotonic clock."""
        if not self._host_clock:
            return None
        ms = self._cap.get(cv2.CAP_PROP_POS_MSEC)
        return ms / 1000.0 if ms and ms > 0 else None

    def _flush_count(self) -> int:
        if self._flush_frames is not None:
            return self._flush_frames
        n = self._cap.get(cv2.CAP_PROP_BUFFERSIZE)
        return int(n) + 1 if n and n > 0 else 5

    def _capture(self, timeout_s: float) -> Frame:
        cap = self._cap
        t_call = time.monotonic()
        deadline = t_call + timeout_s
        to_discard = None                                 # decided on the first frame without a stamp
        grabbed = 0
        while True:
            if time.monotonic() > deadline:
                raise DeviceTimeoutError(f"{self.name}: no fresh frame within {timeout_s:g} s ({grabbed} "
                                         f"stale frames discarded); check the camera's frame rate and "
                                         f"exposure, or raise the timeout")
            if not cap.grab():
                if time.monotonic() >= deadline:
                    raise DeviceTimeoutError(f"{self.name}: no frame within {timeout_s:g} s; check the "
                                             f"cable and exposure, or raise the timeout")
                raise DeviceError(f"{self.name} stopped delivering frames (disconnected?); reconnect it, "
                                  f"then run the same command again to resume")
            grabbed += 1
            stamp = self._driver_stamp_s()
            if stamp is not None:
                fresh = stamp - self._exposure_s >= t_call     # conservative for end-of-frame stamps
            else:
                if to_discard is None:
                    to_discard = self._flush_count()
                fresh = grabbed > to_discard
            if fresh:
                break
        ok, image = cap.retrieve()
        if not ok or image is None:
            raise DeviceError(f"{self.name}: a frame was grabbed but could not be decoded; reconnect the "
                              f"camera, then resume")
        frame = Frame(image=self._convert(np.asarray(image)),
                      timestamp_s=stamp if stamp is not None else time.monotonic() - self._exposure_s,
                      sequence=self._sequence, exposure_s=self._exposure_s, gain=self._gain)
        self._sequence += 1
        return frame

    def _convert(self, image: np.ndarray) -> np.ndarray:
        if image.ndim == 3 and image.shape[2] == 3:
            return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if self._grey else cv2.COLOR_BGR2RGB)
        if image.ndim == 3 and image.shape[2] == 1:
            image = image[..., 0]
        if image.ndim == 2 and not self._grey:
            return cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
        return image
