"""``scanner demo``: a whole turntable scan on the simulated rig, with an honest report.

The simulated camera, projector and turntable are opened by name through
:mod:`drivers.registry` and driven through the device interfaces exactly as
real ones would be; reconstruction reads only the frames on disk and the rig's
calibration. That calibration is *estimated*: before scanning, a simulated
calibration session (:mod:`scanner.calibration_session`, frames under
``out/calibration/``, reused when finished) calibrates camera, projector,
projector response and turntable axis from images of a board that the rig's
operator moves. Cameras narrower than :data:`MIN_CALIBRATION_WIDTH` are
calibrated at that width (a second simulated rig of the same design) and the
camera model is scaled, as one would calibrate a real camera at full resolution
and scale for a binned mode.

The simulator's ground truth is used after reconstruction, for
``object_placed.ply`` and the report only: the same frames are reconstructed
again with the true calibration (in ``out/true_calibration/``), both
accuracies are reported, and ``report.json["calibration"]`` compares every
estimated parameter with the truth. ``true_calibration=True`` skips the
session and scans with the true calibration (to compare or debug).
"""

from __future__ import annotations

import json
import logging
import platform
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from calibration import frames
from calibration.atomic_io import write_text_atomic
from calibration.errors import ScannerError
from drivers.registry import open_rig
from scanner import __version__, previews
from scanner.calibration_compare import compare_calibrations
from scanner.calibration_session import run_calibration_session
from scanner.capture import capture_view, completed_view, timestamp
from scanner.evaluation import evaluate_mesh
from scanner.graycode import gray_code_sequence
from scanner.ply import write_ply
from scanner.reconstruct import ReconstructOptions, reconstruct
from scanner.registration import RegistrationOptions
from scanner.scan_plan import TurntablePlan, turntable_from_camera
from scanner.working_volume import WorkingVolume

log = logging.getLogger(__name__)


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
    views : int
    seed : int
    camera_width : int or None
        Simulated camera width (None: the rig's default, 1280).
    voxel_m : float or None
        Fusion voxel size; None picks one from the camera resolution.
    progress : bool
    rig_options : dict
        Settings of the simulated rig to change (e.g. ``{"backlash_deg": 0.5}``).
    register : bool
        Refine the view poses by ICP (False: trust the turntable's angles).
    true_calibration : bool
        Skip the calibration session and scan with the simulator's true calibration.
    """

    out_dir: Path
    object_path: Path | None = None
    up: str = "z"
    views: int = 16
    seed: int = 0
    camera_width: int | None = None
    voxel_m: float | None = None
    progress: bool = True
    rig_options: dict = field(default_factory=dict)
    register: bool = True
    true_calibration: bool = False


#: Narrowest camera the calibration session is run at (board corners need ~20 px squares).
MIN_CALIBRATION_WIDTH = 480


def _default_voxel_m(camera_width: int) -> float:
    # About two camera pixels' footprint on the object at 1280 pixels; coarser for smaller cameras.
    return float(np.clip(0.001 * 1280 / camera_width, 0.0007, 0.004))


def run_demo(options: DemoOptions) -> dict:
    """Calibrate, capture, reconstruct and evaluate; returns the report (also written to ``report.json``)."""
    out = Path(options.out_dir)
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    plan = TurntablePlan(views=options.views)
    rig = _open(options, options.camera_width)
    if rig.projector is None or rig.turntable is None or rig.calibration is None:
        raise ScannerError("the demo needs a rig with a projector, a turntable and a calibration")
    volume = WorkingVolume(radius_m=rig.description.get("working_radius_m", WorkingVolume.radius_m),
                           height_m=rig.description.get("working_height_m", WorkingVolume.height_m))
    out.mkdir(parents=True, exist_ok=True)
    _check_session(out, options)

    records, true_angles = [], []
    t = time.perf_counter()
    with rig:
        calibration = rig.calibration if options.true_calibration else _calibrate(out, options, rig, timings)
        calibration.save(out / "calibration.json")
        t = time.perf_counter()
        sequence = gray_code_sequence(*rig.projector.resolution)
        rig.turntable.set_motor(True)
        rig.turntable.home()
        truth_file = out / "ground_truth" / "views.json"
        truth = json.loads(truth_file.read_text()) if truth_file.exists() else {}
        for i, angle in enumerate(tqdm(plan.angles_deg, desc="capture", unit="view",
                                       disable=not options.progress)):
            rec = completed_view(out, i)
            if rec is None:
                rec = capture_view(out, i, angle, camera=rig.camera, projector=rig.projector,
                                   turntable=rig.turntable, sequence=sequence)
                truth[str(i)] = rig.ground_truth.turntable_angle_deg()
                write_text_atomic(truth_file, json.dumps(truth, indent=1))
            records.append(rec)
            true_angles.append(truth.get(str(i)))
        vertices, triangles = rig.ground_truth.object_mesh()
        true_calibration = rig.ground_truth.calibration()
    timings["capture"] = time.perf_counter() - t
    write_ply(out / "object_placed.ply", vertices, triangles,
              comments=["ground truth: the object as placed by the simulator, input vertex order"])

    voxel_m = options.voxel_m or _default_voxel_m(calibration.camera.width)
    recon_options = ReconstructOptions(voxel_m=voxel_m)
    if not options.register:
        recon_options = replace(recon_options, registration=None)
    elif "turntable_repeatability_deg" in rig.description:
        # The stated repeatability of one move; two independent moves separate consecutive views.
        sigma = max(np.sqrt(2.0) * float(rig.description["turntable_repeatability_deg"]), 0.02)
        recon_options = replace(recon_options, registration=RegistrationOptions(turntable_sigma_deg=sigma))
    result = reconstruct(out, records, sequence, calibration, volume, options=recon_options,
                         progress=options.progress)
    timings.update(result.timings_s)

    t = time.perf_counter()
    accuracy = evaluate_mesh(result.vertices, result.triangles, vertices, triangles)
    timings["evaluation"] = time.perf_counter() - t
    t = time.perf_counter()
    _write_previews(out, result)
    timings["previews"] = time.perf_counter() - t
    comparison = None
    if not options.true_calibration:
        # Ground truth, for the report only: the same frames reconstructed with the true calibration.
        t = time.perf_counter()
        twin = out / "true_calibration"
        twin.mkdir(exist_ok=True)
        if not (twin / "frames").exists():
            (twin / "frames").symlink_to(Path("..") / "frames", target_is_directory=True)
        res_true = reconstruct(twin, records, sequence, true_calibration, volume, options=recon_options,
                               progress=options.progress)
        acc_true = evaluate_mesh(res_true.vertices, res_true.triangles, vertices, triangles)
        timings["reconstruct_true_calibration"] = time.perf_counter() - t
        comparison = _calibration_report(calibration, true_calibration, accuracy, acc_true)
    timings["total"] = time.perf_counter() - t_start

    report = {
        "software": {"scanner": __version__, "python": platform.python_version()},
        "created": timestamp(),
        "options": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(options).items()},
        "rig": rig.description,
        "calibration_source": calibration.source,
        "voxel_m": voxel_m,
        "views": len(records),
        "timings_s": timings,
        "per_view_s": {k: {"median": float(np.median(v)), "total": float(np.sum(v))}
                       for k, v in result.stage_s_per_view.items()},
        "points": {"per_view": [s.count for s in result.scans], "total": int(sum(s.count for s in result.scans))},
        "registration": _registration_report(result, calibration, true_calibration, true_angles),
        "mesh": result.mesh_stats.to_dict(),
        "accuracy": accuracy.to_dict(),
    }
    if comparison is not None:
        report["accuracy_true_calibration"] = comparison.pop("accuracy_true_calibration")
        report["calibration"] = comparison
    write_text_atomic(out / "report.json", json.dumps(report, indent=2, default=_json_default))
    return report


def _open(options: DemoOptions, camera_width: int | None):
    return open_rig("sim", object_path=options.object_path, up=options.up, seed=options.seed,
                    camera_width=camera_width, **options.rig_options)


def _calibrate(out: Path, options: DemoOptions, rig, timings: dict):
    """The rig's calibration estimated by a calibration session (at least MIN_CALIBRATION_WIDTH wide)."""
    t = time.perf_counter()
    width = rig.camera.resolution[0]
    folder = out / "calibration"
    if width >= MIN_CALIBRATION_WIDTH:
        calibration = run_calibration_session(folder, rig)
    else:
        cal_rig = _open(options, MIN_CALIBRATION_WIDTH)
        with cal_rig:
            calibration = run_calibration_session(folder, cal_rig)
        calibration.camera = calibration.camera.scaled(width / calibration.camera.width)
        if calibration.camera.shape != rig.camera.resolution[::-1]:
            raise ScannerError(f"a {width}-pixel camera is not a scaled {MIN_CALIBRATION_WIDTH}-pixel one; "
                               f"run the demo with --camera-width {MIN_CALIBRATION_WIDTH} or more")
    timings["calibration"] = time.perf_counter() - t
    return calibration


def _calibration_report(calibration, true_calibration, accuracy, acc_true) -> dict:
    """Estimated vs true calibration, and the scan's accuracy with each."""
    out = compare_calibrations(calibration, true_calibration)
    out["quality"] = calibration.quality
    est, true = accuracy.to_dict(), acc_true.to_dict()
    out["accuracy_true_calibration"] = true
    a, b = est.get("accuracy_median_m"), true.get("accuracy_median_m")
    out["accuracy_median_ratio"] = None if not a or not b else float(a / b)
    return out


def _check_session(out: Path, options: DemoOptions) -> None:
    """Refuse to resume a folder captured with other settings (its frames would be mixed)."""
    manifest = out / "session.json"
    settings = {"object": str(options.object_path) if options.object_path else None, "up": options.up,
                "views": options.views, "seed": options.seed, "camera_width": options.camera_width,
                "rig_options": options.rig_options}
    if manifest.exists():
        old = json.loads(manifest.read_text()).get("settings")
        if old != settings:
            raise ScannerError(f"{out} holds a session captured with other settings ({old}); "
                               f"use another --out folder or delete this one")
    else:
        write_text_atomic(manifest, json.dumps({"software": f"scanner {__version__}", "created": timestamp(),
                                                "method": "graycode", "settings": settings}, indent=1))


def _registration_report(result, calibration, true_calibration, true_angles) -> dict:
    """Pose errors of the initial (reported-angle) and refined poses against the true ones.

    ``absolute``: against the true turntable frame. ``relative``: of each view
    relative to view 0 (free of the gauge choice, since registration keeps
    view 0's initial pose).
    """
    out: dict = {}
    if any(a is None for a in true_angles):
        return out
    truth = [turntable_from_camera(true_calibration.camera_from_base, a) for a in true_angles]
    initial = [turntable_from_camera(calibration.camera_from_base, s.angle_deg) for s in result.scans]
    refined = [s.turntable_from_camera for s in result.scans]

    def stats(poses, relative: bool) -> dict:
        errs = []
        for pose, true_pose in zip(poses, truth):
            if relative:
                pose, true_pose = frames.invert(poses[0]) @ pose, frames.invert(truth[0]) @ true_pose
            errs.append(frames.rotation_angle_deg((frames.invert(true_pose) @ pose)[:3, :3]))
        return {"median": float(np.median(errs)), "max": float(np.max(errs))}

    for name, poses in (("initial", initial), ("refined", refined)):
        out[f"{name}_rotation_error_deg"] = {"absolute": stats(poses, False), "relative_to_view0": stats(poses, True)}
    if result.registration is not None:
        edges = result.registration.edges
        out["edges"] = len(edges)
        out["edges_accepted"] = int(sum(bool(e.accepted) for e in edges))
        out["timings_s"] = result.registration.timings_s
    return out


def _write_previews(out: Path, result) -> None:
    p = out / "previews"
    fv = result.first_view
    if fv is not None:
        dec = fv.decoding
        previews.write_image(p / "columns.png", previews.colour_map(fv.projector_x, dec.column_valid))
        previews.write_image(p / "valid.png", previews.mask_image(dec.column_valid & dec.row_valid))
        previews.write_image(p / "depth.png", previews.colour_map(fv.scan.depth, fv.scan.valid))
    previews.write_image(p / "mesh.png", previews.render_mesh(result.vertices, result.triangles))


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")
