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
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from calibration.atomic_io import write_bytes_atomic, write_text_atomic
from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from drivers.registry import open_rig
from scanner import __version__
from scanner.demo.calibration import calibrate_sim_rig, measure_projector_latency
from scanner.demo.colour_evaluation import evaluate_colour
from scanner.demo.evaluation import evaluate_mesh, evaluate_observed, genus, observed_fraction
from scanner.demo.report import (
    calibration_report,
    json_default,
    method_row,
    registration_report,
    write_previews,
)
from scanner.fusion.support import measured_points, mesh_support
from scanner.io.ply import read_ply, write_ply
from scanner.io.removed_frames import KEEP_FRAMES
from scanner.merge.passes import register_passes
from scanner.merge.register_and_fuse import fuse
from scanner.methods import ScanPlan, get_method, method_names
from scanner.progress.events import task
from scanner.rig_calibration.prune import prune_calibration_frames
from scanner.rig_calibration.session import CalibrationSessionOptions
from scanner.sessions.prune import prune_session_frames
from scanner.sessions.reconstruct import default_options, reconstruct_session
from scanner.sessions.start import resume_scan, start_scan
from scanner.sessions.streaming import StreamingReconstruction

log = logging.getLogger(__name__)

#: Turntable stops per method when ``views`` is not given (a laser sweep needs many).
DEFAULT_VIEWS = {"laser": 180}
#: Methods that use the simulated rig's second camera (calibrated as a stereo pair).
STEREO_METHODS = ("active-stereo", "sl-stereo")
STRUCTURED_LIGHT_VIEWS = 16
#: ``quick``: a first look in well under a minute; stops per method, camera width, calibration plan.
QUICK_VIEWS = {"laser": 48}
QUICK_STRUCTURED_LIGHT_VIEWS = 8
QUICK_CAMERA_WIDTH = 320
QUICK_CALIBRATION = CalibrationSessionOptions(hand_poses=8, turntable_angles_deg=(-40.0, 0.0, 40.0))
QUICK_EVALUATION_SAMPLES = 50_000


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
        Refine the view poses by ICP (False: trust the turntable's angles); None: yes, for every
        method (the laser's sector scans too: each sector's pose is refined as a whole, with the
        turntable prior of the calibration; the stations within a sector keep their reported angles).
    true_calibration : bool
        Skip the calibration session and scan with the simulator's true calibration.
    rig_profile : {"realistic", "ideal", "harsh"}
        How hard the simulated rig is (:mod:`sim.profiles`); ``rig_options`` change single settings on top.
    stream : bool
        Reconstruct each station while the next is captured (:mod:`scanner.sessions.streaming`);
        False: after the whole capture. The mesh is the same either way.
    quick : bool
        A first look: a smaller camera (:data:`QUICK_CAMERA_WIDTH`) and fewer stops unless given,
        a shorter calibration session (8 board poses, 3 on the turntable), no second reconstruction
        with the true calibration, and fewer samples for the accuracy figures.
    keep_frames : {"decoded", "all", "none"}
        What stays on disk of the frames once they are used: ``decoded`` (default) keeps each
        session's range scans and the frames that colour them and each calibration view's white
        frame, enough to resume and to reprocess from the range scans; ``all`` every frame (to decode
        again, with other options); ``none`` no frame (:mod:`scanner.sessions.prune`,
        :mod:`scanner.rig_calibration.prune`).
    passes : int
        Turntable passes per method: after the first (upright), the simulated operator lays the
        object down in another position for each further pass; the passes are registered to each
        other and fused with no closure on the platform (``merged_<method>/``, then ``mesh.ply``).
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
    stream: bool = True
    quick: bool = False
    keep_frames: str = "decoded"
    passes: int = 1

    def views_for(self, method: str) -> int:
        if self.views is not None:
            return self.views
        if self.quick:
            return QUICK_VIEWS.get(method, QUICK_STRUCTURED_LIGHT_VIEWS)
        return DEFAULT_VIEWS.get(method, STRUCTURED_LIGHT_VIEWS)

    @property
    def simulated_camera_width(self) -> int | None:
        """The camera width to simulate (None: the rig's own)."""
        if self.camera_width is None and self.quick:
            return QUICK_CAMERA_WIDTH
        return self.camera_width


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
    if method in STEREO_METHODS:
        rig_options.setdefault("stereo", True)             # the second camera
    return rig_options


def rig_text(options: DemoOptions, method: str, calibration_file: str | None) -> str:
    """The rig file of the demo's simulated rig for ``method``."""
    lines = [f"calibration = {_toml(calibration_file)}"] if calibration_file else []
    lines += [f'name = "simulated turntable rig ({method})"',
              "[camera]", 'backend = "sim"', "[turntable]", 'backend = "sim"']
    lines += ["[laser]", 'backend = "sim"'] if method == "laser" else ["[projector]", 'backend = "sim"']
    if method in STEREO_METHODS:
        lines += ["[right_camera]", 'backend = "sim"']
    lines += ["[scan]", f"method = {_toml(method)}", f"views = {options.views_for(method)}"]
    if options.method_options:
        lines.append("[scan.options]")
        lines += [f"{k} = {_toml(v)}" for k, v in options.method_options.items()]
    lines += ["[sim]", f"seed = {int(options.seed)}", f"up = {_toml(options.up)}",
              f"profile = {_toml(options.rig_profile)}"]
    if options.simulated_camera_width is not None:
        lines.append(f"camera_width = {int(options.simulated_camera_width)}")
    if options.object_path is not None:
        lines.append(f"object = {_toml(Path(options.object_path).resolve())}")
    rig_options = _method_rig_options(options, method)
    if rig_options:
        lines.append("[sim.options]")
        lines += [f"{k} = {_toml(v)}" for k, v in rig_options.items()]
    return "\n".join(lines) + "\n"


def _open_sim(options: DemoOptions, method: str, camera_width: int | None = None, *, stereo: bool = False):
    rig_options = _method_rig_options(options, method)
    if stereo:
        rig_options.setdefault("stereo", True)
    return open_rig("sim", object_path=options.object_path, up=options.up, seed=options.seed,
                    camera_width=camera_width or options.simulated_camera_width, profile=options.rig_profile,
                    **rig_options)


def _check_settings(out: Path, options: DemoOptions) -> None:
    """Refuse to resume a folder made with other settings (its frames and calibration would be mixed)."""
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(options).items()
                if k not in ("out_dir", "progress", "methods", "voxel_m", "register", "keep_frames", "passes", "stream")}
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
    if options.keep_frames not in KEEP_FRAMES:
        raise ScannerError(f"keep_frames must be one of {', '.join(KEEP_FRAMES)}, got {options.keep_frames!r}")
    unknown = [m for m in options.methods if m not in method_names()]
    if unknown or not options.methods:
        raise ScannerError(f"unknown method(s) {', '.join(unknown) or '(none given)'}; "
                           f"valid: {', '.join(method_names())}")
    out = Path(options.out_dir)
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    # Building the rig checks the object and every rig option, and the methods their options, before
    # anything is written: a mistyped option must not leave a demo.json that then refuses the corrected command.
    stereo = any(m in STEREO_METHODS for m in options.methods)
    rig = _open_sim(options, options.methods[0], stereo=stereo)
    if str(options.rig_options.get("object_colour", "")) == "patches" and "camera_colour" not in options.rig_options:
        log.warning("the simulated camera is monochrome, so the mesh's colours will be grey; add "
                    "--rig-option camera_colour=true for a colour camera")
    projector_size = None if rig.projector is None else tuple(rig.projector.resolution)
    for method in options.methods:
        get_method(method, options.method_options).stations(ScanPlan.evenly(options.views_for(method)),
                                                            projector_size=projector_size)
    out.mkdir(parents=True, exist_ok=True)
    _check_settings(out, options)

    # 1. Calibration: what the scans use. The true calibration is kept for the report only.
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
            with task("calibration", "calibration session (the simulated operator places the board)",
                      enabled=options.progress):
                calibration = calibrate_sim_rig(out / "calibration", rig, lasers="laser" in options.methods,
                                                stereo=stereo,
                                                reopen=lambda width: _open_sim(options, options.methods[0], width,
                                                                               stereo=stereo),
                                                options=QUICK_CALIBRATION if options.quick else None)
            timings["calibration"] = time.perf_counter() - t
            prune_calibration_frames(out / "calibration", options.keep_frames)
    calibration.save(out / "calibration.json")

    # 2-4. One session per method.
    reports = {}
    for method in options.methods:
        reports[method] = _scan_and_evaluate(out, options, method, calibration, true_calibration)
    first = options.methods[0]
    main_mesh = out / (f"merged_{first}" if options.passes > 1 else f"scan_{first}") / "mesh.ply"
    write_bytes_atomic(out / "mesh.ply", main_mesh.read_bytes())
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
        "mesh": main["passes"]["mesh"] if "passes" in main else main["mesh"],
        "accuracy": main["passes"]["accuracy"] if "passes" in main else main["accuracy"],
        "colour": main["colour"],
        "observed": main.get("observed") if "passes" not in main else None,
        "synthesised": main["synthesised"] if "passes" not in main else None,
        "genus": main["passes"]["genus"] if "passes" in main else main["genus"],
        "rig_profile": options.rig_profile,
        "methods": {m: r for m, r in reports.items()},
        "comparison": [method_row(m, r) for m, r in reports.items()],
    }
    if not options.true_calibration:
        twin = main.get("accuracy_true_calibration", {})   # not reconstructed by a quick demo
        report["accuracy_true_calibration"] = twin or None
        report["observed_true_calibration"] = main.get("observed_true_calibration")
        report["calibration"] = calibration_report(calibration, true_calibration,
                                                   main.get("observed") or main["accuracy"],
                                                   main.get("observed_true_calibration") or twin)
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
    register = options.register if options.register is not None else True

    def stream(session):
        if session.frames_removed:      # a finished run, resumed: reprocessed from its range scans
            return None
        return StreamingReconstruction(session, options=default_options(session, voxel_m=options.voxel_m,
                                                                         register_views=register),
                                       progress=options.progress)
    t = time.perf_counter()
    scan = resume_scan if (folder / "session.json").exists() else start_scan
    where = (folder,) if scan is resume_scan else (rig_path, folder)
    outcome = scan(*where, progress=options.progress, rig=rig, stream=stream if options.stream else None)
    session = outcome.session
    timings["capture"] = time.perf_counter() - t
    recon = default_options(session, voxel_m=options.voxel_m, register_views=register)
    # A session whose frames were removed (a finished run, resumed) reprocesses from its range scans.
    stage = "poses" if session.frames_removed else "scans"
    t = time.perf_counter()
    if outcome.streaming is not None:
        result = outcome.streaming.finish()
    else:
        result = reconstruct_session(session, options=recon, progress=options.progress, from_stage=stage)
    timings["reconstruct"] = time.perf_counter() - t
    timings.update({f"reconstruct_{k}": v for k, v in result.timings_s.items()})
    truth = read_ply(folder / "ground_truth" / "object_placed.ply")
    t = time.perf_counter()
    samples = {"samples": QUICK_EVALUATION_SAMPLES} if options.quick else {}
    with task("evaluation", f"accuracy against the ground truth ({method})", enabled=options.progress):
        accuracy = evaluate_mesh(result.vertices, result.triangles, truth.vertices, truth.triangles, **samples)
        honest = honest_figures(result, truth, folder / "ground_truth", recon)
    timings["evaluation"] = time.perf_counter() - t
    colour = None
    if result.colours is not None:
        t = time.perf_counter()
        colour = evaluate_colour(result.vertices, result.colours, truth.vertices, truth.triangles,
                                 rig.ground_truth.surface_albedo, max_distance_m=accuracy.threshold_m)
        timings["colour_evaluation"] = time.perf_counter() - t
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
        "colour": None if colour is None else colour.to_dict(),
    }
    twin_dir = folder / "true_calibration"
    if calibration is not true_calibration and not options.quick and (
            stage == "scans" or (twin_dir / "scans" / "index.json").exists()):
        # Ground truth, for the report only: the same frames reconstructed with the true calibration.
        t = time.perf_counter()
        with task("twin_reconstruction", f"twin reconstruction ({method}): the same frames with the TRUE "
                  f"calibration, for the report's comparison only", enabled=options.progress):
            twin = reconstruct_session(session, options=recon, progress=options.progress, from_stage=stage,
                                       calibration=true_calibration, work_dir=twin_dir)
            report["accuracy_true_calibration"] = evaluate_mesh(twin.vertices, twin.triangles, truth.vertices,
                                                                truth.triangles).to_dict()
            twin_honest = honest_figures(twin, truth, folder / "ground_truth", recon)
            if "observed" in twin_honest:
                report["observed_true_calibration"] = twin_honest["observed"]
        timings["reconstruct_true_calibration"] = time.perf_counter() - t
    if options.passes > 1:
        t = time.perf_counter()
        report["passes"] = _more_passes(out, options, method, calibration, result, truth, recon)
        timings["passes"] = time.perf_counter() - t
    write_text_atomic(folder / "report.json", json.dumps(report, indent=2, default=json_default))
    prune_session_frames(session, options.keep_frames)
    return report


def _more_passes(out: Path, options: DemoOptions, method: str, calibration: RigCalibration, first, truth,
                 recon) -> dict:
    """Passes 2.. with the object laid down by the simulated operator; registered to pass 1 and fused."""
    passes = [first.scans]
    for k in range(2, options.passes + 1):
        folder = out / f"scan_{method}_pass{k}"
        folder.mkdir(parents=True, exist_ok=True)
        rig_path = folder / "rig.toml"
        write_text_atomic(rig_path, rig_text(options, method, "../calibration.json"))
        rig = _open_sim(options, method)
        rig.calibration = calibration
        rig.operator.place_object(k - 1)         # the operator lays the object down for this pass
        if (folder / "session.json").exists():
            session = resume_scan(folder, progress=options.progress, rig=rig).session
        else:
            session = start_scan(rig_path, folder, progress=options.progress, rig=rig).session
        passes.append(reconstruct_session(session, options=default_options(session, voxel_m=options.voxel_m),
                                          progress=options.progress).scans)
        prune_session_frames(session, options.keep_frames)
    kept, alignments = register_passes(passes)
    merged_options = replace(recon, close_on_platform=False, registration=None)
    mesh = fuse([s for p in kept for s in p], merged_options, progress=options.progress)
    folder = out / f"merged_{method}"
    write_ply(folder / "mesh.ply", mesh.vertices, mesh.triangles, mesh.normals,
              comments=[f"scanner {__version__}", f"{len(kept)} passes of method {method}, merged"],
              colours=mesh.colours)
    accuracy = evaluate_mesh(mesh.vertices, mesh.triangles, truth.vertices, truth.triangles)
    result = {"count": options.passes, "merged": len(kept), "alignments": [a.to_dict() for a in alignments],
              "mesh": mesh.stats.to_dict(), "accuracy": accuracy.to_dict(), "platform_closure": False,
              "genus": {"mesh": genus(mesh.vertices, mesh.triangles), "truth": genus(truth.vertices, truth.triangles)}}
    write_text_atomic(folder / "report.json", json.dumps(result, indent=2, default=json_default))
    return result

