"""Other scanners' captures as sessions of this project (``scanner import``).

One module per source format, listed in ``FORMATS``; each defines ``NAME``, ``Options`` (a
frozen dataclass, set with ``scanner import --option NAME=VALUE``), ``detect(folder)``,
``read_source(folder, options)`` (find and check every input file), ``calibrate(source,
options)`` (a rig calibration from the source's calibration images, with this project's
estimators), ``plan(source, options)`` and ``sense_of``/``with_sense`` (the stations in the
turntable's true sense). :func:`import_capture` runs them and writes the session
(:mod:`scanner.importers.base`), which ``scanner reconstruct`` then turns into a mesh.

This package sits beside :mod:`scanner.demo`: it uses the session layout
(:mod:`scanner.sessions`) and the calibration of rigs from images (:mod:`scanner.rig_calibration`),
which must not import each other.
"""

from __future__ import annotations

import importlib
import json
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.importers.base import check_out, resumable, write_session
from scanner.methods.base import parse_options
from scanner.progress.events import task
from scanner.sessions.folder import Session

log = logging.getLogger(__name__)

#: Format name -> module under scanner.importers.
FORMATS: dict[str, str] = {"desktop-turntable": "scanner.importers.desktop_turntable"}


def format_names() -> list[str]:
    return sorted(FORMATS)


def format_module(name: str) -> ModuleType:
    if name not in FORMATS:
        raise ScannerError(f"unknown import format {name!r}; formats: {', '.join(format_names())}")
    return importlib.import_module(FORMATS[name])


def detect_format(folder: Path) -> str:
    """The one format whose layout ``folder`` has; a :class:`ScannerError` if none or several match."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ScannerError(f"{folder} is not a folder; give the folder of the capture to import")
    found = [name for name in format_names() if format_module(name).detect(folder)]
    if len(found) != 1:
        raise ScannerError(f"{folder} {'matches no' if not found else 'matches several'} known capture layout"
                           f"{'s (' + ', '.join(found) + ')' if found else ''}; pass --format "
                           f"({', '.join(format_names())})")
    return found[0]


@dataclass
class ImportResult:
    session: Session
    format: str
    calibrated: bool            # False: the calibration came from --calibration or a resumed import
    seconds: float


def import_capture(folder: str | Path, out: str | Path, *, format: str | None = None,
                   options: Mapping[str, str] | None = None, calibration: RigCalibration | None = None,
                   progress: bool = False) -> ImportResult:
    """Import the capture in ``folder`` as the session ``out`` (resuming an interrupted import there).

    ``calibration`` replaces the one estimated from the source's calibration images.
    """
    t0 = time.perf_counter()
    folder, out = Path(folder), Path(out)
    name = format or detect_format(folder)
    module = format_module(name)
    opts = parse_options(module.Options, dict(options or {}), what=f"import format {name!r}")
    check_out(folder, out)
    source = module.read_source(folder, opts)
    plan = module.plan(source, opts)
    existing = Session(out) if (out / "session.json").exists() else None
    if existing is not None and calibration is not None and \
            json.dumps(calibration.to_dict()) != json.dumps(existing.calibration.to_dict()):
        raise ScannerError(f"{out} already holds an import with another calibration; to use this one, run "
                           f"'scanner reconstruct {out} --calibration FILE', or import into a new --out folder")
    if existing is not None:
        calibration = existing.calibration     # resuming: its calibration (the plan is checked below)
    calibrated = calibration is None
    if calibrated:
        with task("calibration", f"calibration from the images of {folder.name}", enabled=progress):
            calibration = module.calibrate(source, opts)
    plan = module.with_sense(plan, module.sense_of(calibration, opts))
    plan.calibration = calibration
    if existing is not None:
        resumable(out, plan)
    if calibrated and hasattr(module, "stored_comparison"):
        plan.report["stored_calibration_difference"] = module.stored_comparison(source, calibration)
    plan.report["calibration_quality"] = calibration.quality
    session = write_session(plan, out, progress=progress)
    return ImportResult(session, name, calibrated, time.perf_counter() - t0)
