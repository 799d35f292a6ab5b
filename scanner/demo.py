"""``scanner demo``: a whole turntable scan on the simulated rig, with an honest report.

The simulated camera, projector and turntable are opened by name through
:mod:`drivers.registry` and driven through the device interfaces exactly as
real ones would be; reconstruction reads only the frames on disk and the rig's
calibration. The simulator's ground truth is used after reconstruction, for
``object_placed.ply`` and the accuracy figures of ``report.json`` only.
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


def _default_voxel_m(camera_width: int) -> float:
    # About two camera pixels' footprint on the object at 1280 pixels; coarser for smaller cameras.
    return float(np.clip(0.001 * 1280 / camera_width, 0.0007, 0.004))


def run_demo(options: DemoOptions) -> dict:
    """Capture, reconstruct and evaluate; returns the report (also written to ``report.json``)."""
    out = Path(options.out_dir)
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    plan = TurntablePlan(views=options.views)
    rig = open_rig("sim", object_path=options.object_path, up=options.up, seed=options.seed,
                   camera_width=options.camera_width, **options.rig_options)
    if rig.projector is None or rig.turntable is None or rig.calibration is None:
        raise ScannerError("the demo needs a rig with a projector, a turntable and a calibration")
    calibration = rig.calibration
    volume = WorkingVolume(radius_m=rig.description.get("working_radius_m", WorkingVolume.radius_m),
                           height_m=rig.description.get("working_height_m", WorkingVolume.height_m))
    out.mkdir(parents=True, exist_ok=True)
    _check_session(out, options)
    calibration.save(out / "calibration.json")

    records, true_angles = [], []
    t = time.perf_counter()
    with rig:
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
    write_text_atomic(out / "report.json", json.dumps(report, indent=2, default=_json_default))
    return report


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
