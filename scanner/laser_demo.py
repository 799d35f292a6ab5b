"""A whole laser-line turntable scan on the simulated rig, scored against the ground truth.

The rig is built from a rig file (``backend = "sim"`` for the camera, the
turntable and the lasers), i.e. through :func:`drivers.registry.open_rig` and
the device interfaces; the session's frames are written to disk before
anything is decoded (:func:`scanner.scan_session.start_scan`), then
reconstructed by :func:`scanner.session_reconstruct.reconstruct_session` with
the ``laser`` method, and the mesh is compared with the object the simulator
placed (``ground_truth/object_placed.ply``, written by the capture and read
only here).

The rig's calibration must contain its laser planes; ``calibration`` (a file)
replaces the rig's own, e.g. a ``scanner calibrate laser`` result.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

from calibration.atomic_io import write_text_atomic
from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.evaluation import evaluate_mesh
from scanner.ply import read_ply
from scanner.scan_session import start_scan
from scanner.session_reconstruct import default_options, reconstruct_session

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LaserDemoOptions:
    """Options of :func:`run_laser_demo`.

    Attributes
    ----------
    out_dir : Path
        A new or empty folder.
    views : int
        Turntable stations over one revolution (320: 1.125 degrees a step).
    camera_width : int or None
        Simulated camera width (None: 1280).
    seed : int
    object_path : Path or None
        Mesh to scan; None: the built-in vase.
    sectors : int
        Range scans per revolution.
    register : bool
        Refine the sector poses by ICP (False: the turntable's angles).
    progress : bool
    """

    out_dir: Path
    views: int = 320
    camera_width: int | None = None
    seed: int = 0
    object_path: Path | None = None
    sectors: int = 16
    register: bool = False
    progress: bool = False


def _rig_text(options: LaserDemoOptions, calibration_file: str | None) -> str:
    lines = [f'calibration = "{calibration_file}"'] if calibration_file else []
    lines += ['name = "simulated laser turntable"',
              '[camera]', 'backend = "sim"', '[turntable]', 'backend = "sim"', '[laser]', 'backend = "sim"',
              '[scan]', 'method = "laser"', f"views = {int(options.views)}",
              '[scan.options]', f"sectors = {int(options.sectors)}",
              '[sim]', f"seed = {int(options.seed)}"]
    if options.camera_width is not None:
        lines.append(f"camera_width = {int(options.camera_width)}")
    if options.object_path is not None:
        lines.append(f'object = "{Path(options.object_path).resolve()}"')
    return "\n".join(lines) + "\n"


def run_laser_demo(options: LaserDemoOptions, *, calibration: RigCalibration | None = None) -> dict:
    """Capture, reconstruct and evaluate a simulated laser scan; returns the report (also ``report.json``)."""
    out = Path(options.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if (out / "session.json").exists():
        raise ScannerError(f"{out} already holds a session; choose another folder")
    cal_name = None
    if calibration is not None:
        if not calibration.laser_planes:
            raise ScannerError("the calibration given has no laser planes; calibrate them with "
                               "'scanner calibrate laser'")
        cal_name = "calibration.json"
        calibration.save(out / cal_name)
    rig_path = out / "rig.toml"
    write_text_atomic(rig_path, _rig_text(options, cal_name))
    timings = {}
    t = time.perf_counter()
    outcome = start_scan(rig_path, out, progress=options.progress)
    timings["capture"] = time.perf_counter() - t
    session = outcome.session
    if not session.calibration.laser_planes:
        raise ScannerError("the simulated rig's calibration has no laser planes: pass a calibration with "
                           "them (e.g. from 'scanner calibrate laser')")
    recon_options = default_options(session, register_views=options.register)
    t = time.perf_counter()
    result = reconstruct_session(session, options=recon_options, progress=options.progress)
    timings["reconstruct"] = time.perf_counter() - t
    truth = read_ply(out / "ground_truth" / "object_placed.ply")
    accuracy = evaluate_mesh(result.vertices, result.triangles, truth.vertices, truth.triangles)
    report = {
        "method": "laser", "views": options.views, "sectors": options.sectors,
        "camera": list(session.manifest.camera_size), "voxel_m": recon_options.voxel_m,
        "timings_s": {**timings, **result.timings_s},
        "points": {"per_scan": [s.count for s in result.scans], "total": int(sum(s.count for s in result.scans))},
        "mesh": result.mesh_stats.to_dict(), "accuracy": accuracy.to_dict(),
    }
    write_text_atomic(out / "report.json", json.dumps(report, indent=2, default=float))
    return report
