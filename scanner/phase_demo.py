"""A whole phase-shifting turntable scan on the simulated rig, scored against the ground truth.

The function behind ``scanner demo --method phase``. Like the laser demo it
writes a rig file (camera, projector and turntable ``backend = "sim"``,
``[scan] method = "phase"``), captures through
:func:`scanner.scan_session.start_scan` (frames on disk first), reconstructs
with :func:`scanner.session_reconstruct.reconstruct_session` (the ``phase``
method's range scans, then the shared registration, fusion and meshing), and
compares the mesh with the object the simulator placed
(``ground_truth/object_placed.ply``, read only here).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

from calibration.atomic_io import write_text_atomic
from calibration.errors import ScannerError
from scanner.evaluation import evaluate_mesh
from scanner.ply import read_ply
from scanner.scan_session import start_scan
from scanner.session_reconstruct import default_options, reconstruct_session

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PhaseDemoOptions:
    """Options of :func:`run_phase_demo`.

    Attributes
    ----------
    out_dir : Path
        A new or empty folder.
    views : int
    camera_width : int or None
        Simulated camera width (None: 1280).
    seed : int
    object_path : Path or None
        Mesh to scan; None: the built-in vase.
    method_options : dict of str to str
        Options of the ``phase`` method (e.g. ``{"unwrapping": "temporal"}``).
    rig_options : dict of str to str
        Settings of the simulated rig (``[sim.options]``, e.g. ``{"ambient": "0.3"}``).
    exposures_s : tuple of float
        Several exposures for a merged (HDR) capture; empty: the camera's own.
    register : bool
        Refine the view poses by ICP.
    progress : bool
    """

    out_dir: Path
    views: int = 16
    camera_width: int | None = None
    seed: int = 0
    object_path: Path | None = None
    method_options: dict = field(default_factory=dict)
    rig_options: dict = field(default_factory=dict)
    exposures_s: tuple[float, ...] = ()
    register: bool = True
    progress: bool = False


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    return json.dumps(str(value))


def _rig_text(options: PhaseDemoOptions) -> str:
    lines = ['name = "simulated phase-shifting turntable"',
             '[camera]', 'backend = "sim"', '[projector]', 'backend = "sim"', '[turntable]', 'backend = "sim"',
             '[scan]', 'method = "phase"', f"views = {int(options.views)}"]
    if options.exposures_s:
        lines.append("exposures_s = [" + ", ".join(repr(float(e)) for e in options.exposures_s) + "]")
    if options.method_options:
        lines.append("[scan.options]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in options.method_options.items()]
    lines += ["[sim]", f"seed = {int(options.seed)}"]
    if options.camera_width is not None:
        lines.append(f"camera_width = {int(options.camera_width)}")
    if options.object_path is not None:
        lines.append(f"object = {json.dumps(str(Path(options.object_path).resolve()))}")
    if options.rig_options:
        lines.append("[sim.options]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in options.rig_options.items()]
    return "\n".join(lines) + "\n"


def run_phase_demo(options: PhaseDemoOptions) -> dict:
    """Capture, reconstruct and evaluate a simulated phase-shifting scan; returns the report (also ``report.json``)."""
    out = Path(options.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if (out / "session.json").exists():
        raise ScannerError(f"{out} already holds a session; choose another folder")
    rig_path = out / "rig.toml"
    write_text_atomic(rig_path, _rig_text(options))
    timings = {}
    t = time.perf_counter()
    outcome = start_scan(rig_path, out, progress=options.progress)
    timings["capture"] = time.perf_counter() - t
    session = outcome.session
    recon_options = default_options(session, register_views=options.register)
    t = time.perf_counter()
    result = reconstruct_session(session, options=recon_options, progress=options.progress)
    timings["reconstruct"] = time.perf_counter() - t
    truth = read_ply(out / "ground_truth" / "object_placed.ply")
    accuracy = evaluate_mesh(result.vertices, result.triangles, truth.vertices, truth.triangles)
    report = {
        "method": "phase", "method_options": session.manifest.method_options, "views": options.views,
        "camera": list(session.manifest.camera_size), "voxel_m": recon_options.voxel_m,
        "timings_s": {**timings, **result.timings_s},
        "points": {"per_view": [s.count for s in result.scans], "total": int(sum(s.count for s in result.scans))},
        "mesh": result.mesh_stats.to_dict(), "accuracy": accuracy.to_dict(),
    }
    write_text_atomic(out / "report.json", json.dumps(report, indent=2, default=float))
    return report
