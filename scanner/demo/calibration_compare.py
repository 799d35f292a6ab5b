"""An estimated rig calibration against the true one, per parameter (for simulated-rig reports)."""

from __future__ import annotations

import numpy as np

from calibration import frames
from calibration.camera_model import CameraModel
from calibration.rig_calibration import RigCalibration


def _intrinsics(est: CameraModel, true: CameraModel) -> dict:
    ke, kt = est.K, true.K
    n = max(est.dist.size, true.dist.size)
    de, dt = np.zeros(n), np.zeros(n)
    de[: est.dist.size], dt[: true.dist.size] = est.dist, true.dist
    return {
        "size": [int(est.width), int(est.height)],
        "fx": {"estimated": float(ke[0, 0]), "true": float(kt[0, 0]),
               "error_percent": float((ke[0, 0] / kt[0, 0] - 1) * 100)},
        "fy": {"estimated": float(ke[1, 1]), "true": float(kt[1, 1]),
               "error_percent": float((ke[1, 1] / kt[1, 1] - 1) * 100)},
        "cx": {"estimated": float(ke[0, 2]), "true": float(kt[0, 2]), "error_px": float(ke[0, 2] - kt[0, 2])},
        "cy": {"estimated": float(ke[1, 2]), "true": float(kt[1, 2]), "error_px": float(ke[1, 2] - kt[1, 2])},
        "distortion": {"estimated": de.tolist(), "true": dt.tolist()},
        "rms_px": est.rms_px,
    }


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    return float(np.rad2deg(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def compare_calibrations(estimated: RigCalibration, true: RigCalibration) -> dict:
    """JSON-ready comparison: intrinsics, ``camera_from_projector``, turntable axis, laser planes, gamma.

    Pixel errors are at ``estimated``'s resolution (the two must have one camera size).
    """
    out: dict = {"source": estimated.source, "camera": _intrinsics(estimated.camera, true.camera)}
    if estimated.projector is not None and true.projector is not None:
        out["projector"] = _intrinsics(estimated.projector, true.projector)
        rel = frames.invert(true.camera_from_projector) @ estimated.camera_from_projector
        te, tt = estimated.camera_from_projector[:3, 3], true.camera_from_projector[:3, 3]
        out["camera_from_projector"] = {
            "rotation_error_deg": frames.rotation_angle_deg(rel[:3, :3]),
            "translation_error_mm": float(np.linalg.norm(te - tt) * 1000),
            "translation_mm": {"estimated": (te * 1000).tolist(), "true": (tt * 1000).tolist()},
        }
    ae, at = estimated.camera_from_base[:3, 2], true.camera_from_base[:3, 2]
    pe, pt = estimated.camera_from_base[:3, 3], true.camera_from_base[:3, 3]
    d = pe - pt
    across = d - (d @ at) * at
    out["turntable"] = {
        "axis_direction_error_deg": _angle_deg(ae, at),
        "axis_point_error_mm": float(np.linalg.norm(across) * 1000),
        "platform_height_error_mm": float(d @ at * 1000),
        "base_rotation_error_deg": frames.rotation_angle_deg(
            (frames.invert(true.camera_from_base) @ estimated.camera_from_base)[:3, :3]),
    }
    if estimated.laser_planes and len(estimated.laser_planes) == len(true.laser_planes):
        out["laser_planes"] = []
        for pe_, pt_ in zip(estimated.laser_planes, true.laser_planes):
            sign = 1.0 if pe_.normal @ pt_.normal >= 0 else -1.0       # a plane's normal has two signs
            out["laser_planes"].append({
                "normal_error_deg": _angle_deg(sign * pe_.normal, pt_.normal),
                "distance_error_mm": float((sign * pe_.distance_m - pt_.distance_m) * 1000),
                "residual_mm": pe_.residual_mm})
    true_gamma = true.projector_gamma
    out["projector_gamma"] = {"estimated": estimated.projector_gamma, "true": true_gamma,
                              "error": None if estimated.projector_gamma is None or true_gamma is None
                              else float(estimated.projector_gamma - true_gamma)}
    return out
