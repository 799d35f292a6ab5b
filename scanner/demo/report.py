"""The parts of the demo's report that compare with the simulator's ground truth, and its previews."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from calibration import frames
from calibration.rig_calibration import RigCalibration
from scanner.demo.calibration_compare import compare_calibrations
from scanner.geometry.turntable_pose import turntable_from_camera
from scanner.io import previews
from scanner.sessions.folder import Session


def calibration_report(calibration: RigCalibration, true_calibration: RigCalibration,
                       accuracy: dict, accuracy_true: dict) -> dict:
    """Estimated vs true calibration, per parameter, and the scan's accuracy with each."""
    out = compare_calibrations(calibration, true_calibration)
    out["quality"] = calibration.quality
    a, b = accuracy.get("accuracy_median_m"), accuracy_true.get("accuracy_median_m")
    out["accuracy_median_ratio"] = None if not a or not b else float(a / b)
    return out


def _true_angles(session: Session) -> list[float] | None:
    angles = []
    for station in session.manifest.stations:
        path = session.path / "ground_truth" / f"station_{station.index:03d}.json"
        if not path.exists():
            return None
        angles.append(json.loads(path.read_text())["true_angle_deg"])
    return angles


def registration_report(session: Session, result, calibration: RigCalibration,
                        true_calibration: RigCalibration) -> dict:
    """Rotation errors of the initial (reported-angle) and refined view poses against the true ones.

    ``absolute``: against the true turntable frame; ``relative_to_view0``: of
    each view relative to view 0 (free of the gauge choice, since registration
    keeps view 0's initial pose). Only for one range scan per station.

    The refined camera poses are the registration's corrections applied to the initial ones,
    not the scans' own poses: a stereo scan's points live in the *rectified* left camera's
    frame (its pose includes the rectifying rotation, 0.19 deg on the simulated rig), which
    compared with a camera pose would count that rotation as a registration error.
    """
    out: dict = {}
    true_angles = _true_angles(session)
    if true_angles is None or len(true_angles) != len(result.scans):
        return out
    truth = [turntable_from_camera(true_calibration.camera_from_base, a) for a in true_angles]
    initial = [turntable_from_camera(calibration.camera_from_base, s.angle_deg) for s in result.scans]
    reg = result.registration
    if reg is not None:
        refined = [c @ p for c, p in zip(reg.corrections, initial)]
    else:   # poses loaded from an earlier run: the scans' frame is offset from the camera's by view 0's
        offset = frames.invert(frames.invert(initial[0]) @ result.scans[0].turntable_from_camera)
        refined = [s.turntable_from_camera @ offset for s in result.scans]

    def stats(poses, relative: bool) -> dict:
        errs = []
        for pose, true_pose in zip(poses, truth):
            if relative:
                pose, true_pose = frames.invert(poses[0]) @ pose, frames.invert(truth[0]) @ true_pose
            errs.append(frames.rotation_angle_deg((frames.invert(true_pose) @ pose)[:3, :3]))
        return {"median": float(np.median(errs)), "max": float(np.max(errs))}

    for name, poses in (("initial", initial), ("refined", refined)):
        out[f"{name}_rotation_error_deg"] = {"absolute": stats(poses, False), "relative_to_view0": stats(poses, True)}
    if reg is not None:
        edges = reg.edges
        out["edges"] = len(edges)
        out["edges_accepted"] = int(sum(bool(e.accepted) for e in edges))
        out["timings_s"] = reg.timings_s
    return out


def method_row(method: str, report: dict) -> dict:
    """One row of the methods' comparison table: figures over the observed surface when known."""
    acc = report.get("observed") or report["accuracy"]
    rel = acc.get("relative_to_diagonal", {})
    true = report.get("observed_true_calibration") or report.get("accuracy_true_calibration", {})
    synth = report.get("synthesised", {})
    return {
        "method": method,
        "views": report["views"],
        "frames_per_view": report["frames_per_view"],
        "median_mm": None if acc.get("accuracy_median_m") is None else acc["accuracy_median_m"] * 1000,
        "median_pct_diagonal": None if rel.get("accuracy_median") is None else rel["accuracy_median"] * 100,
        "completeness": acc.get("completeness"),
        "f_score": acc.get("f_score"),
        "synthesised_share": synth.get("synthesised_share"),
        "watertight": report["mesh"].get("watertight"),
        "genus": report.get("genus", {}).get("mesh"),
        "median_mm_true_calibration": None if true.get("accuracy_median_m") is None
        else true["accuracy_median_m"] * 1000,
        "capture_s": report["timings_s"].get("capture"),
        "reconstruct_s": report["timings_s"].get("reconstruct"),
    }


def write_previews(folder: Path, result) -> None:
    """A depth map of the first range scan and a shaded render of the mesh (PNG)."""
    if result.scans:
        scan = result.scans[0]
        previews.write_image(folder / "depth.png", previews.colour_map(scan.depth, scan.valid))
        previews.write_image(folder / "valid.png", previews.mask_image(scan.valid))
    previews.write_image(folder / "mesh.png", previews.render_mesh(result.vertices, result.triangles))
    if getattr(result, "colours", None) is not None:
        previews.write_image(folder / "mesh_colour.png", previews.render_mesh(
            result.vertices, result.triangles, colours=result.colours))


def json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")
