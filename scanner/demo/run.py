"""``scanner demo``: whole turntable scans on the simulated rig, with an honest report.

The demo is a real scan session on the simulated rig, done as a user with
hardware would do it:

1. **Calibration** (``out/calibration/``): a simulated calibration session
   (:mod:`scanner.rig_calibration.session`) estimates the camera, projector,
   projector response and turntable axis from board images the rig's operator
   poses; for the laser method, the laser planes too
   (:mod:`scanner.rig_calibration.laser_session`). The estimate is
   ``out/calibration.json``.
2. **Scan** (``out/scan_<method>/``, one session per method): a rig file
   (``rig.toml``, naming the ``sim`` backend and ``../calibration.json``) and
   :func:`scanner.sessions.start.start_scan`: every frame on disk before
   processing; running the demo again resumes.
3. **Reconstruction** with the estimated calibration
   (:func:`scanner.sessions.reconstruct.reconstruct_session`), exactly as
   ``scanner reconstruct out/scan_<method>`` would.
4. **Report**: the simulator's ground truth is read only now, for the
   accuracy of the mesh, for the same frames reconstructed with the *true*
   calibration (``out/scan_<method>/true_calibration/``), and for a
   per-parameter comparison of the estimated calibration with the truth.

Several methods (``methods=("gray", "phase", ...)``) scan the same object on
the same rig; the report then has a comparison table. ``true_calibration=True``
skips the calibration session (to compare or debug).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from calibration.atomic_io import write_bytes_atomic, write_text_atomic
from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from drivers.registry import open_rig
from scanner import __version__
from scanner.demo.calibration import calibrate_sim_rig, measure_projector_latency
from scanner.demo.evaluation import evaluate_mesh, evaluate_observed, genus, observed_fraction
from scanner.demo.report import (
    calibration_report,
    json_default,
    method_row,
    registration_report,
    write_previews,
)
from scanner.fusion.support import measured_points, mesh_support
from scanner.io.ply import read_ply
from scanner.methods import method_names
from scanner.sessions.reconstruct import default_options, reconstruct_session
from scanner.sessions.start import resume_scan, start_scan

log = logging.getLogger(__name__)

#: Turntable stops per method when ``views`` is not given (a laser sweep needs many).
DEFAULT_VIEWS = {"laser": 180}
STRUCTURED_LIGHT_VIEWS = 16


@dataclass(frozen=True)
class DemoOptions:
    """Options of :func:`run_demo`.

    Attributes
    ----------
    out_dir : Path
    object_path : Path or None
        Mesh to scan (metres); None scans the built-in object.
    up : {"z", "y"}
        The mesh's up axis.
    methods : tuple of str
        Scan methods (``gray``, ``phase``, ``colour``, ``laser``), each a session on the same rig.
    views : int or None
        Turntable stops; None: 16 for structured light, 180 for the laser.
    seed : int
    camera_width : int or None
        Simulated camera width (None: the rig's default, 1280).
    voxel_m : float or None
        Fusion voxel size; None picks one from the camera resolution.
    progress : bool
    rig_options : dict
        Settings of the simulated rig to change (e.g. ``{"backlash_deg": 0.5}``).
    method_options : dict
        Options of the scan method(s), by name (e.g. ``{"unwrapping": "temporal"}``).
    register : bool or None
        Refine the view poses by ICP (False: trust the turntable's angles); None: yes for structured
        light, no for the laser (its sector scans are built from the reported angles of many
        stations, and the turntable's small per-move errors average out within a sector).
    true_calibration : bool
        Skip the calibration session and scan with the simulator's true calibration.
    rig_profile : {"realistic", "ideal", "harsh"}
        How hard the simulated rig is (:mod:`sim.profiles`); ``rig_options`` change single settings on top.
    """

    out_dir: Path
    object_path: Path | None = None
    up: str = "z"
    methods: tuple[str, ...] = ("gray",)
    views: int | None = None
    seed: int = 0
    camera_width: int | None = None
    voxel_m: float | None = None
    progress: bool = True
    rig_options: dict = field(default_factory=dict)
    method_options: dict = field(default_factory=dict)
    register: bool | None = None
    true_calibration: bool = False
    rig_profile: str = "realistic"

    def views_for(self, method: str) -> int:
        return self.views if self.views is not None else DEFAULT_VIEWS.get(method, STRUCTURED_LIGHT_VIEWS)


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    return json.dumps(str(value))


def _method_rig_options(options: DemoOptions, method: str) -> dict:
    rig_options = dict(options.rig_options)
    if method == "colour":
        rig_options.setdefault("camera_colour", True)      # one-shot colour stripes need a colour camera
    return rig_options


def rig_text(options: DemoOptions, method: str, calibration_file: str | None) -> str:
    """The rig file of the demo's simulated rig for ``method``."""
    lines = [f"calibration = {_toml(calibration_file)}"] if calibration_file else []
    lines += [f'name = "simulated turntable rig ({method})"',
              "[camera]", 'backend = "sim"', "[turntable]", 'backend = "sim"']
    lines += ["[laser]", 'backend = "sim"'] if method == "laser" else ["[projector]", 'backend = "sim"']
    lines += ["[scan]", f"method = {_toml(method)}", f"views = {options.views_for(method)}"]
    if options.method_options:
        lines.append("[scan.options]")
        lines += [f"{k} = {_toml(v)}" for k, v in options.method_options.items()]
    lines += ["[sim]", f"seed = {int(options.seed)}", f"up = {_toml(options.up)}",
              f"profile = {_toml(options.rig_profile)}"]
    if options.camera_width is not None:
        lines.append(f"camera_width = {int(options.camera_width)}")
    if options.object_path is not None:
        lines.append(f"object = {_toml(Path(options.object_path).resolve())}")
    rig_options = _method_rig_options(options, method)
    if rig_options:
        lines.append("[sim.options]")
        lines += [f"{k} = {_toml(v)}" for k, v in rig_options.items()]
    return "\n".join(lines) + "\n"


def _open_sim(options: DemoOptions, method: str, camera_width: int | None = None):
    return open_rig("sim", object_path=options.object_path, up=options.up, seed=options.seed,
                    camera_width=camera_width or options.camera_width, profile=options.rig_profile,
                    **_method_rig_options(options, method))


def _check_settings(out: Path, options: DemoOptions) -> None:
    """Refuse to resume a folder made with other settings (its frames and calibration would be mixed)."""
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(options).items()
                if k not in ("out_dir", "progress", "methods", "voxel_m", "register")}
    path = out / "demo.json"
    if path.exists():
        old = json.loads(path.read_text()).get("settings")
        if old != json.loads(json.dumps(settings)):
            raise ScannerError(f"{out} holds a demo made with other settings ({old}); use another --out folder "
                               f"or delete this one")
    else:
        write_text_atomic(path, json.dumps({"software": f"scanner {__version__}", "settings": settings}, indent=1))


def run_demo(options: DemoOptions) -> dict:
    """Calibrate, scan with each method, reconstruct and evaluate; returns the report (also ``report.json``)."""
    unknown = [m for m in options.methods if m not in method_names()]
    if unknown or not options.methods:
        raise ScannerError(f"unknown method(s) {', '.join(unknown) or '(none given)'}; "
                           f"valid: {', '.join(method_names())}")
    out = Path(options.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _check_settings(out, options)
    t_start = time.perf_counter()
    timings: dict[str, float] = {}

    # 1. Calibration: what the scans use. The true calibration is kept for the report only.
    rig = _open_sim(options, options.methods[0])
    with rig:
        true_calibration = rig.ground_truth.calibration()
        if options.true_calibration:
            # The true geometry, but the projector's latency is measured as ever: it is not geometry,
            # and a capture that does not wait for the pattern sees the previous one.
            calibration = true_calibration
            latency = measure_projector_latency(out / "calibration", rig)
            if latency is not None:
                latency.store_in(calibration)
        else:
            t = time.perf_counter()
            calibration = calibrate_sim_rig(out / "calibration", rig, lasers="laser" in options.methods,
                                            reopen=lambda width: _open_sim(options, options.methods[0], width))
            timings["calibration"] = time.perf_counter() - t
    calibration.save(out / "calibration.json")

    # 2-4. One session per method.
    reports = {}
    for method in options.methods:
        reports[method] = _scan_and_evaluate(out, options, method, calibration, true_calibration)
    first = options.methods[0]
    write_bytes_atomic(out / "mesh.ply", (out / f"scan_{first}" / "mesh.ply").read_bytes())
    write_bytes_atomic(out / "object_placed.ply",
                       (out / f"scan_{first}" / "ground_truth" / "object_placed.ply").read_bytes())
    timings["total"] = time.perf_counter() - t_start

    main = reports[first]
    report = {
        "software": {"scanner": __version__},
        "options": json.loads(json.dumps(asdict(options), default=json_default)),
        "calibration_source": calibration.source,
        "timings_s": {**timings, **{f"{m}_{k}": v for m, r in reports.items() for k, v in r["timings_s"].items()}},
        "method": first,
        "views": main["views"],
        "points": main["points"],
        "registration": main["registration"],
        "mesh": main["mesh"],
        "accuracy": main["accuracy"],
        "observed": main.get("observed"),
        "synthesised": main["synthesised"],
        "genus": main["genus"],
        "rig_profile": options.rig_profile,
        "methods": {m: r for m, r in reports.items()},
        "comparison": [method_row(m, r) for m, r in reports.items()],
    }
    if not options.true_calibration:
        report["accuracy_true_calibration"] = main["accuracy_true_calibration"]
        report["observed_true_calibration"] = main.get("observed_true_calibration")
        report["calibration"] = calibration_report(calibration, true_calibration, main.get("observed") or main["accuracy"],
                                                   main.get("observed_true_calibration")
                                                   or main["accuracy_true_calibration"])
    write_text_atomic(out / "report.json", json.dumps(report, indent=2, default=json_default))
    return report


def honest_figures(result, truth, ground_truth: Path, recon) -> dict:
    """The report's figures over what was observed, and apart what was synthesised, with the genus.

    ``observed``: accuracy of the measured mesh and completeness of the observed true surface
    (:func:`scanner.demo.evaluation.evaluate_observed`); ``synthesised``: areas and shares of
    the mesh no measurement supports (:mod:`scanner.fusion.support`); ``genus``: of the mesh and
    of the truth.
    """
    rim = max(recon.max_rim_height_m, 6 * recon.voxel_m)
    support = mesh_support(result.vertices, result.triangles, measured_points(result.scans),
                           radius_m=2.0 * recon.voxel_m, closure_height_m=rim)
    out = {"synthesised": support.summary(),
           "genus": {"mesh": genus(result.vertices, result.triangles), "truth": genus(truth.vertices, truth.triangles)}}
    observed = observed_fraction(ground_truth, len(truth.triangles))
    if observed is not None:
        out["observed"] = evaluate_observed(result.vertices, result.triangles, support.measured, truth.vertices,
                                            truth.triangles, observed).to_dict()
    return out


def _scan_and_evaluate(out: Path, options: DemoOptions, method: str, calibration: RigCalibration,
                       true_calibration: RigCalibration) -> dict:
    folder = out / f"scan_{method}"
    folder.mkdir(parents=True, exist_ok=True)
    rig_path = folder / "rig.toml"
    write_text_atomic(rig_path, rig_text(options, method, "../calibration.json"))
    timings: dict[str, float] = {}
    rig = _open_sim(options, method)
    rig.calibration = calibration
    t = time.perf_counter()
    if (folder / "session.json").exists():
        session = resume_scan(folder, progress=options.progress, rig=rig).session
    else:
        session = start_scan(rig_path, folder, progress=options.progress, rig=rig).session
    timings["capture"] = time.perf_counter() - t
    register = options.register if options.register is not None else method != "laser"
    recon = default_options(session, voxel_m=options.voxel_m, register_views=register)
    t = time.perf_counter()
    result = reconstruct_session(session, options=recon, progress=options.progress)
    timings["reconstruct"] = time.perf_counter() - t
    timings.update({f"reconstruct_{k}": v for k, v in result.timings_s.items()})
    truth = read_ply(folder / "ground_truth" / "object_placed.ply")
    t = time.perf_counter()
    accuracy = evaluate_mesh(result.vertices, result.triangles, truth.vertices, truth.triangles)
    honest = honest_figures(result, truth, folder / "ground_truth", recon)
    timings["evaluation"] = time.perf_counter() - t
    write_previews(folder / "previews", result)
    report = {
        "method": method, "method_options": session.manifest.method_options,
        "views": len(session.manifest.stations),
        "frames_per_view": len(session.manifest.stations[0].frames),
        "camera": list(session.manifest.camera_size), "voxel_m": recon.voxel_m,
        "timings_s": timings,
        "per_view_s": {k: {"median": float(np.median(v)), "total": float(np.sum(v))}
                       for k, v in result.stage_s_per_view.items() if v},
        "points": {"per_scan": [s.count for s in result.scans], "total": int(sum(s.count for s in result.scans))},
        "registration": registration_report(session, result, calibration, true_calibration),
        "mesh": result.mesh_stats.to_dict(), "accuracy": accuracy.to_dict(), **honest,
    }
    if calibration is not true_calibration:
        # Ground truth, for the report only: the same frames reconstructed with the true calibration.
        t = time.perf_counter()
        twin = reconstruct_session(session, options=recon, progress=options.progress,
                                   calibration=true_calibration, work_dir=folder / "true_calibration")
        report["accuracy_true_calibration"] = evaluate_mesh(twin.vertices, twin.triangles, truth.vertices,
                                                            truth.triangles).to_dict()
        twin_honest = honest_figures(twin, truth, folder / "ground_truth", recon)
        if "observed" in twin_honest:
            report["observed_true_calibration"] = twin_honest["observed"]
        timings["reconstruct_true_calibration"] = time.perf_counter() - t
    write_text_atomic(folder / "report.json", json.dumps(report, indent=2, default=json_default))
    return report

