"""Starting and resuming scans: a rig file and a session folder in, captured stations out.

:func:`start_scan` builds the rig from its rig file, opens it, writes the new
session's manifest (the devices' resolutions are known only once they are
open) and captures. :func:`resume_scan` rebuilds the rig from the session's
copy of the rig file, refuses devices or settings that differ from the
session's, and captures the stations that are not complete. A simulated rig's
ground truth is stored under ``ground_truth/`` for evaluation; reconstruction
never reads it.

Resuming on a turntable without a home sensor (Ciclop, FabScan): the new run
declares the platform's current position to be angle zero. A scan that stops
(finished, interrupted or after a device fault) turns the platform back to
its start when the turntable still answers; after a power loss or a killed
process, turn it back to the start mark by hand before resuming.
Registration corrects small differences.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from calibration.atomic_io import atomic_path, is_storage_error, storage_error, write_text_atomic
from calibration.errors import ScannerError
from drivers.rig import Rig
from scanner import __version__
from scanner.geometry.working_volume import WorkingVolume
from scanner.io.frames import DEFAULT_FRAME_FORMAT
from scanner.methods import ScanMethod, Station, get_method
from scanner.sessions.capture import CaptureFault, CaptureSummary, FaultPolicy, capture_session
from scanner.sessions.folder import Manifest, Session, StationRecord
from scanner.sessions.rig_file import RigFile, build_rig, load_rig_file, parse_rig_file

log = logging.getLogger(__name__)


@dataclass
class ScanOutcome:
    session: Session
    summary: CaptureSummary
    #: The reconstruction that ran beside the capture (``stream=``), to be finished; else None.
    streaming: Any = None


def _software() -> dict:
    return {"scanner": __version__, "python": platform.python_version(), "numpy": np.__version__,
            "opencv": cv2.__version__}


def _device_record(role: str, device, spec) -> dict:
    rec = {"backend": spec.backend if spec is not None else "?", "driver": type(device).__name__,
           "name": device.name, "settings": {k: str(v) for k, v in (spec.settings if spec else ())}}
    for attr in ("resolution", "count", "firmware_version", "version", "serial_number", "device_id"):
        try:
            value = getattr(device, attr)
        except Exception as e:   # noqa: BLE001  (a property of a device that cannot answer now)
            log.debug("%s: no %s (%s)", role, attr, e)
            continue
        if value is not None and not callable(value):
            rec[attr] = list(value) if isinstance(value, tuple) else value
    board = getattr(device, "board", None)      # a turntable or laser view of a serial board
    if board is not None:
        rec["board"] = {"driver": type(board).__name__, "port": str(getattr(board, "port", "")),
                        "firmware_version": getattr(board, "firmware_version", None)}
    return rec


def _devices(rig: Rig, rig_file: RigFile) -> dict:
    specs = {d.role: d for d in rig_file.devices()}
    out = {role: _device_record(role, dev, specs.get(role)) for role, dev in
           (("camera", rig.camera), ("right_camera", rig.cameras.get("right")), ("projector", rig.projector),
            ("turntable", rig.turntable), ("laser", rig.laser)) if dev is not None}
    if rig.description:
        out["rig"] = rig.description
    return out


def working_volume(rig: Rig, rig_file: RigFile) -> WorkingVolume:
    scan, desc = rig_file.scan, rig.description
    return WorkingVolume(radius_m=scan.working_radius_m or desc.get("working_radius_m", WorkingVolume.radius_m),
                         height_m=scan.working_height_m or desc.get("working_height_m", WorkingVolume.height_m))


def _manifest(rig: Rig, rig_file: RigFile, method: ScanMethod, views: int | None) -> Manifest:
    plan = rig_file.scan.plan(views=views)
    projector_size = rig.projector.resolution if rig.projector is not None else None
    stations = method.stations(plan, projector_size=projector_size)
    volume = working_volume(rig, rig_file)
    # Only what the rig file states: a simulated rig's description carries its simulator's own error
    # figures, which no reconstruction may read (the registration prior comes from the calibration).
    repeat = rig_file.scan.turntable_repeatability_deg
    return Manifest(time.strftime("%Y-%m-%dT%H:%M:%S%z"), _software(), str(rig_file.path), rig_file.text,
                    _devices(rig, rig_file), "", method.name, method.options_dict(capture_only=True), plan,
                    tuple(stations), projector_size, tuple(rig.camera.resolution), volume.radius_m,
                    volume.height_m, repeat, DEFAULT_FRAME_FORMAT)


def _ground_truth(session: Session, rig: Rig):
    """Store the simulator's object once and each station's true angle; None for real rigs."""
    if rig.ground_truth is None:
        return None
    from scanner.io.ply import write_ply

    gt = session.path / "ground_truth"
    if not (gt / "object_placed.ply").exists():
        v, f = rig.ground_truth.object_mesh()
        write_ply(gt / "object_placed.ply", v, f, comments=["ground truth: the object as placed by the simulator"])

    truth = rig.ground_truth
    observed = getattr(truth, "observed_samples", None)
    light = "laser" if session.manifest.method == "laser" else "projector"
    step_deg = 360.0 / max(len(session.manifest.stations), 1)

    def hook(record: StationRecord) -> None:
        station = {"index": record.index, "true_angle_deg": truth.turntable_angle_deg(),
                   "reported_angle_deg": record.angle_deg}
        if hasattr(truth, "camera_from_turntable"):
            station["camera_from_turntable"] = np.asarray(truth.camera_from_turntable()).tolist()
        if observed is not None:     # which parts of the true surface this station saw lit (for the report)
            with atomic_path(gt / f"observed_{record.index:03d}.npy") as tmp, open(tmp, "wb") as f:
                np.save(f, np.packbits(observed(light, band_deg=step_deg)))
        write_text_atomic(gt / f"station_{record.index:03d}.json", json.dumps(station))
    return hook


def _capture(session: Session, rig: Rig, method: ScanMethod, policy: FaultPolicy, progress: bool,
             stream: Callable[[Session], Any] | None = None) -> tuple[CaptureSummary, Any]:
    """Capture; with ``stream``, hand every completed station to ``stream(session)`` as it is written."""
    try:
        truth = _ground_truth(session, rig)
    except OSError as e:
        if not is_storage_error(e):
            raise
        raise CaptureFault(f"before station 0: {storage_error(e, folder=session.path, then=None)}",
                           station=0) from None
    streaming = stream(session) if stream is not None else None
    if streaming is None:
        return capture_session(session, rig, method, policy=policy, progress=progress, after_station=truth), None

    def after_station(record: StationRecord) -> None:
        if truth is not None:
            truth(record)
        streaming.submit(record)

    streaming.submit_completed()            # stations captured by an earlier run
    try:
        summary = capture_session(session, rig, method, policy=policy, progress=progress,
                                  after_station=after_station)
    except BaseException:
        streaming.abandon()
        raise
    return summary, streaming


def _with_calibrated_response(method: ScanMethod, calibration) -> ScanMethod:
    """A method that pre-distorts its patterns (``projector_gamma`` option) takes the calibrated
    projector gamma when the rig file does not set one."""
    options = method.options
    if getattr(options, "projector_gamma", 0.0) is None and calibration.projector_gamma is not None:
        log.info("patterns pre-distorted for the calibrated projector gamma %.3f", calibration.projector_gamma)
        return type(method)(dataclasses.replace(options, projector_gamma=float(calibration.projector_gamma)))
    return method


def start_scan(rig_path: str | Path, out: str | Path, *, method: str | None = None, views: int | None = None,
               progress: bool = True, rig: Rig | None = None,
               stream: Callable[[Session], Any] | None = None) -> ScanOutcome:
    """Create session ``out`` for the rig file ``rig_path`` and capture it.

    ``rig`` replaces the rig the file describes (e.g. devices wrapped for a
    test); the session still records the rig file. ``stream``: called with the
    new session, returns a :class:`scanner.sessions.streaming.StreamingReconstruction`
    that processes each station while the next is captured (``outcome.streaming``;
    call its ``finish()``).
    """
    rig_file = load_rig_file(rig_path)
    scan_method = get_method(method or rig_file.scan.method,
                             dict(rig_file.scan.options) if method in (None, rig_file.scan.method) else {})
    out = Path(out)
    if (out / "session.json").exists():
        raise ScannerError(f"{out} already holds a session; resume it with 'scanner scan --resume {out}' "
                           f"or choose another --out folder")
    rig = rig if rig is not None else build_rig(rig_file)
    with rig:
        if rig.calibration is None and hasattr(rig.camera, "factory_calibration"):
            rig.calibration = rig.camera.factory_calibration()       # e.g. an OAK's, read once it is open
        if rig.calibration is None:
            raise ScannerError(f"{rig_file.path.name} names no calibration and its devices have none; calibrate "
                               f"the rig ('scanner calibrate ...') and set calibration = \"FILE.json\" in it")
        scan_method = _with_calibrated_response(scan_method, rig.calibration)
        manifest = _manifest(rig, rig_file, scan_method, views)
        try:
            session = Session.create(out, manifest, rig.calibration)
        except OSError as e:
            if not is_storage_error(e):
                raise
            raise storage_error(e, folder=out if out.exists() else out.parent,
                                then="start the scan again") from None
        summary, streaming = _capture(session, rig, scan_method, rig_file.faults, progress, stream)
    return ScanOutcome(session, summary, streaming)


def session_rig_file(session: Session) -> RigFile:
    """The session's copy of its rig file, with paths relative to where the rig file was."""
    return parse_rig_file(session.manifest.rig_text, path=Path(session.manifest.rig_file))


def session_method(session: Session, options: dict | None = None) -> ScanMethod:
    """The session's method with its capture options; ``options`` may change the others."""
    m = session.manifest
    rig_file = session_rig_file(session)
    values = dict(rig_file.scan.options) if rig_file.scan.method == m.method else {}
    values.update(m.method_options)
    for name, value in (options or {}).items():
        if name in m.method_options and str(value).lower() != str(m.method_options[name]).lower():
            raise ScannerError(f"option {name} of method {m.method!r} decides what was captured "
                               f"({name}={m.method_options[name]} in this session); it cannot be changed now")
        values[name] = value
    return get_method(m.method, values)


def _plain(station: Station) -> Station:
    return dataclasses.replace(station, frames=tuple(dataclasses.replace(f, colour=False) for f in station.frames))


def resume_scan(path: str | Path, *, method: str | None = None, views: int | None = None,
                progress: bool = True, rig: Rig | None = None, recapture: tuple[int, ...] = (),
                stream: Callable[[Session], Any] | None = None) -> ScanOutcome:
    """Capture the stations of session ``path`` that are not complete (``rig``, ``stream``: as for
    :func:`start_scan`; the stations captured before are streamed first); ``recapture``: stations
    captured again although complete (e.g. a frame damaged after capture)."""
    session = Session(path)
    for index in recapture:
        session.invalidate(index)
    if recapture:
        log.info("stations %s will be captured again", list(recapture))
    m = session.manifest
    if "import" in m.devices:
        raise ScannerError(f"{path} was imported from {m.devices['import'].get('source')} ('scanner import'); "
                           f"there is nothing to capture: reconstruct it with 'scanner reconstruct {path}'")
    if method is not None and method != m.method:
        raise ScannerError(f"{path} was captured with method {m.method!r}, not {method!r}; resume without "
                           f"--method, or start a new session")
    if views is not None and views != len(m.plan.angles_deg):
        raise ScannerError(f"{path} was planned with {len(m.plan.angles_deg)} views, not {views}; resume "
                           f"without --views, or start a new session")
    rig_file = session_rig_file(session)
    scan_method = session_method(session)
    # The session keeps its own copy of the calibration: the file the rig file names may have moved.
    rig = rig if rig is not None else build_rig(dataclasses.replace(rig_file, calibration=None))
    rig.calibration = session.calibration
    with rig:
        now = (tuple(rig.camera.resolution), rig.projector.resolution if rig.projector is not None else None)
        then = (m.camera_size, m.projector_size)
        if now != then:
            raise ScannerError(f"the rig's camera/projector are now {now} but {path} was captured with {then}; "
                               f"connect the same devices at the same resolutions, or start a new session")
        fresh = scan_method.stations(m.plan, projector_size=m.projector_size)
        # Whether a frame is stored in colour does not change what is captured (sessions from before
        # the flag resume as they were, storing every frame grey).
        if [_plain(s) for s in fresh] != [_plain(s) for s in m.stations]:
            raise ScannerError(f"the stations of {path} differ from what this version of method {m.method!r} "
                               f"plans; resume it with the scanner version that started it ({m.software})")
        summary, streaming = _capture(session, rig, scan_method, rig_file.faults, progress, stream)
    return ScanOutcome(session, summary, streaming)
