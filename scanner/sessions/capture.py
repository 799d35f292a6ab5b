"""Capturing a session's stations through the device interfaces, recovering from what can be recovered.

For each station not yet captured: rotate, then for each frame set the
lasers, the projector pattern and the exposure, discard ``settle_frames``
after any change (the projector's latency), capture, and write the frame file in a
background thread; the station's record is written only after all its files.

Faults, and what happens:

* dropped frames (the camera's sequence number jumps) and stale frames (a
  number or timestamp that does not advance) are detected and the frame is
  captured again, up to ``FaultPolicy.retries`` times;
* a device error (camera timeout or disconnect, turntable timeout or stall,
  serial failure) is retried ``retries`` times when ``on_fault="retry"``,
  and stops the scan at once when ``on_fault="stop"``;
* a move that ends further than ``angle_tolerance_deg`` from its target is a
  stall.

A scan that stops raises :class:`CaptureFault` naming the station, the frame
and the fault; what was captured before stays valid and is not recaptured on
resume. Nothing here knows whether the devices are real or simulated.
"""

from __future__ import annotations

import functools
import logging
import shutil
import time
import uuid
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TypeVar

import cv2
import numpy as np

from calibration.errors import ScannerError
from drivers.errors import DeviceError
from drivers.frame import Frame
from drivers.rig import Rig
from scanner.io.frames import frame_suffix, write_frame
from scanner.io.images import read_8bit
from scanner.methods.base import FrameSpec, ScanMethod, Station
from scanner.progress.events import artifact, task
from scanner.sessions.folder import FrameRecord, Session, StationRecord

log = logging.getLogger(__name__)
T = TypeVar("T")


@dataclass(frozen=True)
class FaultPolicy:
    """What to do when something goes wrong during capture.

    Attributes
    ----------
    on_fault : {"retry", "stop"}
        Device errors: retry (``retries`` times) or stop at once. Stale and
        dropped frames are always captured again (up to ``retries`` times).
    retries : int
    retry_wait_s : float
        Pause before retrying a failed device operation.
    frame_timeout_s : float
        How long a single frame may take.
    angle_tolerance_deg : float
        A move ending further than this from its target is a stall.
    settle_frames : int or None
        Frames discarded after each change of pattern, lasers or exposure;
        None: the calibration's ``projector_latency_frames`` (0 if unknown).
    dropped_frames : {"recapture", "accept"}
        What a gap in the camera's frame numbers means. "recapture": frames
        were dropped, so the frame may predate the pattern: take it again.
        "accept": for a camera whose counter runs on between captures
        (freshness guaranteed by its timestamps instead); only stale frames
        are taken again. The drivers here count returned frames, so
        "recapture" suits them all.
    """

    on_fault: str = "retry"
    retries: int = 2
    retry_wait_s: float = 0.2
    frame_timeout_s: float = 5.0
    angle_tolerance_deg: float = 0.5
    settle_frames: int | None = None
    dropped_frames: str = "recapture"

    def __post_init__(self) -> None:
        if self.on_fault not in ("retry", "stop"):
            raise ValueError(f"on_fault must be 'retry' or 'stop', got {self.on_fault!r}")
        if self.dropped_frames not in ("recapture", "accept"):
            raise ValueError(f"dropped_frames must be 'recapture' or 'accept', got {self.dropped_frames!r}")
        if self.retries < 0 or (self.settle_frames is not None and self.settle_frames < 0):
            raise ValueError("retries and settle_frames must not be negative")


class CaptureFault(ScannerError):
    """The scan stopped at a fault; the session holds every station completed before it."""

    def __init__(self, message: str, *, station: int) -> None:
        super().__init__(message)
        self.station = station


@dataclass
class CaptureSummary:
    run: str
    captured: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)


class _Capturer:
    def __init__(self, session: Session, rig: Rig, method: ScanMethod, policy: FaultPolicy) -> None:
        self.session, self.rig, self.method, self.policy = session, rig, method, policy
        self.base_exposure_s = rig.camera.exposure_s
        cal = session.calibration
        self.settle = policy.settle_frames if policy.settle_frames is not None \
            else int(cal.projector_latency_frames or 0)
        self.run = time.strftime("%Y%m%dT%H%M%S") + "-" + uuid.uuid4().hex[:6]
        self.last: dict[str, Frame] = {}        # per camera: the newest frame seen
        self.state: tuple | None = None
        self.seen: dict[str, tuple] = {}         # per camera: the state of its last frame
        self.images: dict[str, np.ndarray] = {}
        self.suffix = frame_suffix(session.manifest.frame_format)

    # --- fault handling --------------------------------------------------------------------------
    def attempt(self, fn: Callable[[], T], what: str, station: int, events: list[str]) -> T:
        for k in range(self.policy.retries + 1):
            try:
                return fn()
            except DeviceError as e:
                detail = " ".join(str(e).split())
                if self.policy.on_fault == "stop" or k == self.policy.retries:
                    tries = "" if self.policy.on_fault == "stop" else f" ({k + 1} attempts)"
                    raise CaptureFault(f"station {station}: {what} failed{tries}: {detail}",
                                       station=station) from e
                log.warning("station %d: %s failed (%s); retrying", station, what, detail)
                events.append(f"{what}: {detail}; retried")
                time.sleep(self.policy.retry_wait_s)
        raise AssertionError("unreachable")

    def camera(self, name: str):
        return self.rig.camera if name == "camera" else self.rig.cameras[name]

    def grab(self, station: int, events: list[str], camera: str = "camera") -> Frame:
        cam = self.camera(camera)
        what = "camera capture" if camera == "camera" else f"{camera} camera capture"
        return self.attempt(lambda: cam.capture(timeout_s=self.policy.frame_timeout_s), what, station, events)

    # --- one frame -------------------------------------------------------------------------------
    def apply(self, spec: FrameSpec, station: int, events: list[str]) -> bool:
        """Set lasers, pattern and exposure for ``spec``; True if anything changed."""
        rig = self.rig
        exposure = spec.exposure_s if spec.exposure_s is not None else self.base_exposure_s
        state = (spec.pattern, tuple(spec.lasers), exposure)
        camera = self.camera(spec.camera)
        # A camera that has not yet seen this state must let it settle too (a second camera's first
        # frame after a pattern change), even when the devices are already set.
        changed = self.seen.get(spec.camera) != state
        self.seen[spec.camera] = state
        if camera.exposure_s != exposure:
            camera.exposure_s = exposure
        if state == self.state:
            return changed
        if rig.laser is not None:
            for i in range(rig.laser.count):
                on = i < len(spec.lasers) and spec.lasers[i]
                if rig.laser.is_on(i) != on:
                    self.attempt(lambda i=i, on=on: rig.laser.set_laser(i, on),
                                 f"laser {i} {'on' if on else 'off'}", station, events)
        if rig.projector is not None and (self.state is None or self.state[0] != spec.pattern):
            if spec.pattern is None:
                self.attempt(rig.projector.blank, "projector blank", station, events)
            else:
                image = self.images.get(spec.pattern)
                if image is None:
                    image = self.images[spec.pattern] = self.method.pattern_image(spec.pattern,
                                                                                  rig.projector.resolution)
                self.attempt(lambda: rig.projector.show(image), f"projector pattern {spec.pattern}",
                             station, events)
        self.state = state
        return True

    def take(self, spec: FrameSpec, station: int, changed: bool, events: list[str]) -> tuple[Frame, int]:
        """A fresh frame for ``spec`` (its sequence follows the previous one), and how many were discarded."""
        discarded = 0
        settle = self.settle if changed else 0
        cam = spec.camera
        for k in range(self.policy.retries + 1):
            for _ in range(settle):
                self.last[cam] = self.grab(station, events, cam)
                discarded += 1
            frame = self.grab(station, events, cam)
            problem = None
            last = self.last.get(cam)
            if last is not None:
                if frame.sequence <= last.sequence or frame.timestamp_s <= last.timestamp_s:
                    problem = (f"a stale frame (number {frame.sequence} after {last.sequence}, "
                               f"timestamp {frame.timestamp_s:.6f} s after {last.timestamp_s:.6f} s)")
                elif frame.sequence != last.sequence + 1 and self.policy.dropped_frames == "recapture":
                    problem = (f"dropped frames (number jumped from {last.sequence} to "
                               f"{frame.sequence})")
            if frame.sequence > (last.sequence if last is not None else -1):
                self.last[cam] = frame
            if problem is None:
                return frame, discarded
            discarded += 1
            settle = self.settle        # the camera may be behind: let the pattern settle again
            log.warning("station %d frame %s: %s; capturing it again", station, spec.name, problem)
            events.append(f"frame {spec.name}: {problem}; recaptured")
        raise CaptureFault(f"station {station} frame {spec.name}: the {'camera' if cam == 'camera' else cam + ' camera'} "
                           f"keeps delivering {problem} "
                           f"({self.policy.retries + 1} attempts); check the camera's connection and load",
                           station=station)

    # --- one station -----------------------------------------------------------------------------
    def station(self, st: Station) -> StationRecord:
        rig, session = self.rig, self.session
        folder = session.station_dir(st.index)
        if folder.exists():             # a half-captured station: nothing in it is referenced
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        events: list[str] = []
        t0 = time.perf_counter()
        angle = st.angle_deg
        if rig.turntable is not None:
            self.attempt(lambda: self.move(st), f"turntable move to {st.angle_deg:g} deg", st.index, events)
            angle = rig.turntable.position_deg
        t_move = time.perf_counter() - t0
        pending = []
        with ThreadPoolExecutor(1) as writer:
            for k, spec in enumerate(st.frames):
                changed = self.apply(spec, st.index, events)
                frame, discarded = self.take(spec, st.index, changed, events)
                image = frame.image
                if image.ndim == 3 and not (self.method.colour or spec.colour):
                    image = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
                name = f"{k:03d}_{spec.name}{self.suffix}"
                job = writer.submit(write_frame, folder / name, image)
                pending.append((name, spec, frame, image, discarded, job))
            records = tuple(FrameRecord(name, spec.name, spec.pattern, tuple(spec.lasers), frame.exposure_s,
                                        frame.gain, frame.sequence, frame.timestamp_s, job.result(),
                                        str(image.dtype), tuple(image.shape), discarded)
                            for name, spec, frame, image, discarded, job in pending)
        record = StationRecord(st.index, st.angle_deg, float(angle), records, self.run,
                               time.strftime("%Y-%m-%dT%H:%M:%S%z"), tuple(events),
                               {"move": t_move, "total": time.perf_counter() - t0})
        session.write_record(record)
        return record

    def move(self, st: Station) -> None:
        tt = self.rig.turntable
        tt.rotate_to(st.angle_deg)
        err = abs((tt.position_deg - st.angle_deg + 180.0) % 360.0 - 180.0)
        if err > self.policy.angle_tolerance_deg:
            raise DeviceError(f"turntable stalled: it reports {tt.position_deg:.3f} deg after a move to "
                              f"{st.angle_deg:.3f} deg")


def _return_to_start(rig: Rig) -> None:
    """Turn the platform back to angle zero, so a resumed run (which homes where the platform
    stands: turntables without a home sensor) starts from the same place; best effort."""
    tt = rig.turntable
    if tt is None or not tt.is_open or not tt.motor_enabled:
        return
    try:
        tt.rotate_to(0.0)
    except DeviceError as e:
        log.warning("could not turn the platform back to its start (%s): turn it back to the start mark "
                    "by hand before resuming", e)


def _first_image(session: Session, record: StationRecord) -> np.ndarray:
    """The station's first frame (for a live view: the white frame of structured light), as stored."""
    return read_8bit(session.station_dir(record.index) / record.frames[0].file)


def capture_session(session: Session, rig: Rig, method: ScanMethod, *, policy: FaultPolicy = FaultPolicy(),
                    progress: bool = False, after_station: Callable[[StationRecord], None] | None = None
                    ) -> CaptureSummary:
    """Capture every station of ``session`` that is not complete, with the devices of ``rig``.

    The rig's devices must be open (``with rig:``). ``after_station`` is called after each
    station's record is written (e.g. to store a simulator's ground truth).
    Raises :class:`CaptureFault` when a fault stops the scan.
    """
    if not all(d.is_open for d in rig.devices()):
        raise ScannerError("capture_session needs an open rig: call it inside 'with rig:'")
    needs = method.needs()
    if needs.projector and rig.projector is None:
        raise ScannerError(f"method {method.name!r} needs a projector; add a [projector] section to the rig file")
    if needs.lasers and (rig.laser is None or rig.laser.count < needs.lasers):
        raise ScannerError(f"method {method.name!r} needs {needs.lasers} laser(s); add a [laser] section "
                           f"to the rig file")
    if needs.turntable and rig.turntable is None:
        raise ScannerError(f"method {method.name!r} needs a turntable; add a [turntable] section")
    for name in needs.cameras:
        if name not in rig.cameras:
            raise ScannerError(f"method {method.name!r} needs a second camera {name!r}; add a [{name}_camera] "
                               f"section to the rig file (for the simulated rig: stereo = true in [sim.options])")
    cap = _Capturer(session, rig, method, policy)
    summary = CaptureSummary(cap.run)
    todo = []
    for st in session.stations:
        problems = session.record_problems(st.index)
        if not problems:
            summary.skipped.append(st.index)
        else:
            if problems != ["no station record"]:
                log.warning("station %d is captured again: %s", st.index, "; ".join(problems))
            todo.append(st)
    session.write_run(cap.run, captured=[s.index for s in todo], skipped=summary.skipped)
    if not todo:
        return summary
    if rig.turntable is not None:
        cap.attempt(lambda: rig.turntable.set_motor(True), "turntable motor on", todo[0].index, [])
        cap.attempt(rig.turntable.home, "turntable home", todo[0].index, [])
    try:
        with task("capture", f"capture ({method.name})", total=len(todo), unit="station",
                  enabled=progress) as bar:
            for st in todo:
                bar.update(station=st.index, angle_deg=st.angle_deg)
                record = cap.station(st)
                summary.captured.append(st.index)
                if after_station is not None:
                    after_station(record)
                bar.advance()
                artifact("frame", functools.partial(_first_image, session, record), enabled=progress,
                         station=st.index, angle_deg=record.angle_deg)
    finally:
        try:
            rig.camera.exposure_s = cap.base_exposure_s
            for extra in rig.cameras.values():
                extra.exposure_s = cap.base_exposure_s
        except DeviceError as e:          # the camera may be the fault being reported
            log.debug("could not restore the camera's exposure: %s", e)
        _return_to_start(rig)
    if rig.projector is not None:
        rig.projector.blank()
    return summary
