"""Figures of a reconstructed turntable session that need no ground truth (a real capture).

Read from what ``scanner reconstruct`` left in the work folder (``scans/``, ``poses.json``,
``mesh.ply``): how many points, how views half a turn apart (and views far apart) agree where
they see the same surface (:mod:`scanner.geometry.scan_agreement`), with the turntable's poses
and with the registered ones, and how much of the mesh no measurement supports (closed on the
platform, filled holes), with the mesh's own statistics.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from calibration.errors import ScannerError
from scanner.fusion.meshing import mesh_stats
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.scan_agreement import far_view_agreement, half_turn_agreement, unsupported_area
from scanner.io.ply import read_ply


def load_reconstruction(work: Path) -> tuple[list[RangeScan], list[RangeScan], np.ndarray, np.ndarray]:
    """``(scans with the turntable's poses, scans with the refined poses, mesh vertices, triangles)``."""
    work = Path(work)
    index = work / "scans" / "index.json"
    if not index.exists() or not (work / "poses.json").exists() or not (work / "mesh.ply").exists():
        raise ScannerError(f"{work} holds no finished reconstruction (scans/, poses.json, mesh.ply); run "
                           f"'scanner reconstruct' first")
    scans = [RangeScan.load(work / "scans" / f"{label}.npz") for label in json.loads(index.read_text())["scans"]]
    poses = json.loads((work / "poses.json").read_text())["poses"]
    registered = [s.with_pose(np.asarray(p, float)) for s, p in zip(scans, poses)]
    mesh = read_ply(work / "mesh.ply")
    return scans, registered, np.asarray(mesh.vertices, float), np.asarray(mesh.triangles, np.int64)


def self_consistency(work: Path, *, gate_m: float = 0.01, lateral_gate_m: float = 0.001,
                     tolerance_m: float = 0.003, platform_band_m: float = 0.003) -> dict:
    """The figures (JSON-ready) of the reconstruction in ``work``.

    ``gate_m``, ``lateral_gate_m``: the search radius for a point of the other view and how far
    beside it (in its tangent plane) a point may lie and still count as the same surface (see
    :func:`~scanner.geometry.scan_agreement.pair_agreement`); ``tolerance_m``: mesh further than
    this from every measured point is unsupported; ``platform_band_m``: unsupported surface
    lower than this is counted as the closure on the platform.
    """
    scans, registered, v, t = load_reconstruction(work)
    area, share = unsupported_area(v, t, registered, tolerance_m=tolerance_m)
    low = v[t].mean(axis=1)[:, 2] < platform_band_m
    bottom, _ = unsupported_area(v, t[low], registered, tolerance_m=tolerance_m) if low.any() else (0.0, 0.0)
    stats = mesh_stats(v, t).to_dict()
    gates = {"gate_m": gate_m, "lateral_gate_m": lateral_gate_m}
    return {
        "points": int(sum(s.count for s in scans)), "range_scans": len(scans), "gate_mm": gate_m * 1000,
        "lateral_gate_mm": lateral_gate_m * 1000,
        "half_turn": {"turntable": half_turn_agreement(scans, **gates).to_dict(),
                      "registered": half_turn_agreement(registered, **gates).to_dict()},
        "far_views_90deg": {"turntable": far_view_agreement(scans, **gates).to_dict(),
                            "registered": far_view_agreement(registered, **gates).to_dict()},
        "mesh": stats,
        "unsupported": {"tolerance_mm": tolerance_m * 1000, "area_cm2": round(area * 1e4, 3),
                        "share": round(share, 4), "on_platform_cm2": round(bottom * 1e4, 3),
                        "elsewhere_cm2": round((area - bottom) * 1e4, 3)},
    }
