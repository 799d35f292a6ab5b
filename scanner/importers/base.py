"""Writing another scanner's capture as a scan session of this project.

An importer (one module per source format) reads the source folder, calibrates the rig from
its calibration images and describes what it found as an :class:`ImportPlan`: the calibration,
the scan method and its options, and per turntable station its angle and source frame files.
:func:`write_session` then writes the session in the layout :mod:`scanner.sessions.folder`
defines (``session.json``, ``calibration.json``, ``rig.toml``, ``frames/station_NNN/`` with
``station.json``), so ``scanner reconstruct`` takes it like a captured one:

* frames are **copied byte for byte** (a JPEG stays the JPEG the other scanner wrote: re-encoding
  it as PNG would only make it five times larger), their SHA-256 recorded in each station's
  record, which is written after its frames, atomically; the copy is checked against the
  source's checksum;
* the **source is never written to**; every input is checked before the session is created,
  and a bad one is a :class:`ScannerError` naming the file;
* an interrupted import **resumes**: run the same command again and the stations already
  copied (their records intact) are kept; ``import.json``, written last, marks a complete one.

The session's ``rig.toml`` describes the source's devices for the record only (it cannot be
driven from here); its manifest's ``devices["import"]`` names the source, and
:func:`scanner.sessions.start.resume_scan` refuses such a session (there is nothing to capture).
"""

from __future__ import annotations

import hashlib
import json
import logging
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from calibration.atomic_io import write_bytes_atomic, write_text_atomic
from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner import __version__
from scanner.methods import get_method
from scanner.methods.base import ScanPlan, Station
from scanner.progress.events import iterate
from scanner.sessions.folder import MANIFEST, FrameRecord, Manifest, Session, StationRecord

log = logging.getLogger(__name__)

IMPORT_RECORD = "import.json"


@dataclass(frozen=True)
class SourceFrame:
    """One frame of a station: its name in the method's frame plan and its source file."""

    name: str
    path: Path


@dataclass(frozen=True)
class ImportedStation:
    """One turntable stop of the source capture."""

    angle_deg: float
    frames: tuple[SourceFrame, ...]


@dataclass(eq=False)
class ImportPlan:
    """What an importer found in the source folder, ready to be written as a session.

    Attributes
    ----------
    source : Path
    format : str
    calibration : RigCalibration or None
        Filled in by the importer's calibration (or taken from a session being resumed).
    method : str
    method_options : dict
        Every option of the method the source needs (capture and reconstruction ones).
    stations : list of ImportedStation
    camera_size : (width, height)
    working_radius_m, working_height_m : float
    rig_comment : str
        What the session's ``rig.toml`` says about the source's devices.
    report : dict
        Figures to keep in ``import.json`` (the calibration's, the source's own, options).
    """

    source: Path
    format: str
    method: str
    method_options: dict
    stations: list[ImportedStation]
    camera_size: tuple[int, int]
    working_radius_m: float
    working_height_m: float
    calibration: RigCalibration | None = None
    rig_comment: str = ""
    report: dict = field(default_factory=dict)


def file_digest(path: Path) -> tuple[bytes, str]:
    """The bytes of a source file and their SHA-256; a missing or unreadable file is a :class:`ScannerError`."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise ScannerError(f"cannot read {path} ({e.strerror or e}); check the source folder") from None
    return data, hashlib.sha256(data).hexdigest()


def decoded_shape(data: bytes, path: Path) -> tuple[str, tuple[int, ...]]:
    """``(dtype, shape)`` of an encoded image as the session reader decodes it."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ScannerError(f"{path} is not an image OpenCV can decode (damaged or another format); "
                           f"replace it or remove the station")
    return str(img.dtype), tuple(int(v) for v in img.shape)


def _rig_text(plan: ImportPlan) -> str:
    options = "\n".join(f"{k} = {json.dumps(v)}" for k, v in plan.method_options.items() if v is not None)
    lines = [f"# Imported by 'scanner import' from {plan.source} (format {plan.format}).",
             "# It records the source's scanner; those devices cannot be driven from here.",
             *(f"# {line}" for line in plan.rig_comment.splitlines()),
             f'name = "{plan.format} (imported)"', "", "[camera]", 'backend = "opencv"', "",
             "[scan]", f'method = "{plan.method}"', f"views = {len(plan.stations)}",
             f"working_radius_m = {plan.working_radius_m}", f"working_height_m = {plan.working_height_m}",
             "", "[scan.options]", options, ""]
    return "\n".join(lines)


def planned_stations(plan: ImportPlan) -> list[Station]:
    """The stations the plan's method captures at the source's angles, checked against the source's frames."""
    method = get_method(plan.method, plan.method_options)
    planned = method.stations(ScanPlan(tuple(float(s.angle_deg) for s in plan.stations)), projector_size=None)
    for station, source in zip(planned, plan.stations):
        if [f.name for f in station.frames] != [f.name for f in source.frames]:
            raise ScannerError(f"the importer's frames {[f.name for f in source.frames]} are not what method "
                               f"{plan.method!r} reads ({[f.name for f in station.frames]}); this is a bug in "
                               f"the {plan.format} importer")
    return planned


def suggested_voxel_mm(calibration: RigCalibration) -> float:
    """A fusion voxel of about 1.5 camera pixels' footprint at the turntable axis, to 0.5 mm.

    An imported session records it (``devices["import"]["voxel_mm"]`` of its manifest) and
    ``scanner reconstruct`` takes it as the default: the default from the camera's width alone
    (2 mm at 640 px) is made for the simulated rig's distance, and on the desktop turntable's
    webcam (0.42 m away) it joins the ears, tail and head into spurious handles.
    """
    distance_m = float(np.linalg.norm(calibration.camera_from_base[:3, 3]))
    footprint_mm = distance_m / float(calibration.camera.K[0, 0]) * 1000.0
    return float(np.clip(np.round(1.5 * footprint_mm * 2) / 2, 0.5, 4.0))


def _manifest(plan: ImportPlan) -> Manifest:
    method = get_method(plan.method, plan.method_options)
    stations = planned_stations(plan)
    devices = {"camera": {"backend": "imported", "driver": "none", "name": f"camera of the {plan.format} capture",
                          "resolution": list(plan.camera_size)},
               "import": {"format": plan.format, "source": str(plan.source),
                          "voxel_mm": suggested_voxel_mm(plan.calibration)}}
    software = {"scanner": __version__, "python": platform.python_version(), "numpy": np.__version__,
                "opencv": cv2.__version__}
    return Manifest(time.strftime("%Y-%m-%dT%H:%M:%S%z"), software, f"imported:{plan.source}", _rig_text(plan),
                    devices, "", plan.method, method.options_dict(capture_only=True),
                    ScanPlan(tuple(s.angle_deg for s in stations)), tuple(stations), None,
                    tuple(plan.camera_size), plan.working_radius_m, plan.working_height_m, None)


def resumable(out: Path, plan: ImportPlan) -> Session | None:
    """The session at ``out`` if it is an (interrupted or complete) import of the same source, else None.

    Raises if ``out`` holds anything else.
    """
    if not (Path(out) / MANIFEST).exists():
        return None
    session = Session(out)
    source = session.manifest.devices.get("import", {}).get("source")
    if source != str(plan.source):
        raise ScannerError(f"{out} already holds a session{' imported from ' + source if source else ''}; "
                           f"choose another --out folder")
    if len(session.stations) != len(plan.stations):
        raise ScannerError(f"{out} holds an import of {len(session.stations)} stations but {plan.source} now "
                           f"has {len(plan.stations)}; import it into a new --out folder")
    if tuple(session.stations) != tuple(planned_stations(plan)):
        raise ScannerError(f"{out} was imported with other options (its stations' angles or frames differ); "
                           f"import into a new --out folder")
    return session


def _open_or_create(out: Path, plan: ImportPlan) -> Session:
    session = resumable(out, plan)
    if session is not None:
        log.info("resuming the import into %s", out)
        return session
    if plan.calibration is None:
        raise ScannerError("the import has no calibration; this is a bug in the importer")
    return Session.create(out, _manifest(plan), plan.calibration)


def write_session(plan: ImportPlan, out: Path, *, progress: bool = False) -> Session:
    """Write (or complete) the session ``out`` from ``plan``; returns it. The source is only read."""
    out = Path(out)
    check_out(plan.source, out)
    session = _open_or_create(out, plan)
    run = "import-" + time.strftime("%Y%m%dT%H%M%S")
    done = set(session.completed_indices())
    files = []
    t0 = time.perf_counter()
    for index, st in enumerate(iterate(plan.stations, "import", f"import ({plan.format})", unit="station",
                                       enabled=progress)):
        if index in done:
            continue
        folder = session.station_dir(index)
        records = []
        for k, (f, spec) in enumerate(zip(st.frames, session.stations[index].frames)):
            data, sha = file_digest(f.path)
            dtype, shape = decoded_shape(data, f.path)
            if (shape[1], shape[0]) != tuple(plan.camera_size):
                raise ScannerError(f"{f.path} is {shape[1]}x{shape[0]} but the capture's frames are "
                                   f"{plan.camera_size[0]}x{plan.camera_size[1]}; every frame must have one size")
            name = f"{k:03d}_{f.name}{f.path.suffix.lower()}"
            write_bytes_atomic(folder / name, data)
            if hashlib.sha256((folder / name).read_bytes()).hexdigest() != sha:
                raise ScannerError(f"the copy of {f.path} in {folder} does not match the source; check the disk "
                                   f"and run the import again")
            # Exposure, gain and time are not known for another scanner's frames: recorded as 0.
            records.append(FrameRecord(name, spec.name, spec.pattern, tuple(spec.lasers), 0.0, 0.0, k, 0.0, sha,
                                       dtype, shape))
        session.write_record(StationRecord(index, float(st.angle_deg), float(st.angle_deg), tuple(records), run,
                                           time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                           (f"imported from {st.frames[0].path.parent}",)))
    for index, st in enumerate(plan.stations):
        files += [{"station": index, "frame": f.name, "source": str(f.path)} for f in st.frames]
    record = {"format": plan.format, "source": str(plan.source), "software": f"scanner {__version__}",
              "imported": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "stations": len(plan.stations),
              "copy_s": round(time.perf_counter() - t0, 2), **plan.report, "files": files}
    write_text_atomic(out / IMPORT_RECORD, json.dumps(record, indent=1, default=str))
    return session


def check_out(source: Path, out: Path) -> None:
    """The session must not be written into the source folder."""
    if Path(out).resolve() == Path(source).resolve() or Path(source).resolve() in Path(out).resolve().parents:
        raise ScannerError(f"--out {out} is inside the source folder {source}; the source is never written "
                           f"to: choose a folder elsewhere")


def check_files(paths: Sequence[Path], what: str) -> None:
    """Every path must be a readable file (one error naming the first that is not)."""
    for p in paths:
        if not Path(p).is_file():
            raise ScannerError(f"{what}: {p} is missing or not a file; check the source folder")
