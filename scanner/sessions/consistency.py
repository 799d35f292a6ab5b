"""Figures of a reconstructed turntable session that need no ground truth (a real capture).

Read from what ``scanner reconstruct`` left in the work folder (``scans/``, ``poses.json``,
``mesh.ply``): how many points, how views half a turn apart (and views far apart) agree where
they see the same surface (:mod:`scanner.geometry.scan_agreement`), with the turntable's poses
and with the registered ones; where the turntable axis was found from platform markers, how
the markers in the session's own frames agree half a turn apart, before and after registration
(:func:`marker_agreement`: what a one-laser turntable sees twice); and how much of the mesh no
measurement supports (closed on the platform, filled holes), with the mesh's own statistics.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from calibration import frames
from calibration.errors import ScannerError
from calibration.turntable_axis import pairs_apart
from calibration.turntable_markers import MarkerLayout, corner_agreement, corners_in_turntable, detect_markers
from scanner.fusion.meshing import mesh_stats
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.scan_agreement import far_view_agreement, half_turn_agreement, unsupported_area
from scanner.io.ply import read_ply
from scanner.sessions.folder import MANIFEST, Session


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


def marker_agreement(session: Session, scans: list[RangeScan], registered: list[RangeScan], *,
                     min_markers: int = 3, threads: int = 2) -> dict | None:
    """The platform markers in the session's own frames, half a turn apart, before and after registration.

    What every view of a one-laser turntable sees twice, half a turn apart, is the platform (range
    scans half a turn apart share almost no surface): each frame that shows at least
    ``min_markers`` of the markers the calibration measured (their layout is in its
    ``quality["turntable"]``) gives their corners in the turntable frame, through the calibrated
    axis and the frame's angle (``turntable``), and then moved by the pose correction registration
    made to the range scan nearest that frame's angle (``registered``). Figures from
    :func:`calibration.turntable_markers.corner_agreement`; None if the turntable axis was not
    found from platform markers.
    """
    tt = session.calibration.quality.get("turntable") or {}
    if tt.get("method") != "platform markers" or not tt.get("layout") or not scans:
        return None
    layout = MarkerLayout.from_description(tt["marker_size_mm"], tt["layout"])
    dictionary = tt.get("marker_dictionary", "DICT_4X4_50")
    camera, base = session.calibration.camera, session.calibration.camera_from_base
    records = [r for r in (session.read_record(k) for k in session.completed_indices(verify=False)) if r is not None]

    def corners(record):
        image = session.load_frames(record.index, [record.frames[0].name])[0]
        return corners_in_turntable(detect_markers(image, dictionary), layout, camera, base, record.angle_deg,
                                    min_markers=min_markers)

    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        found = list(pool.map(corners, records))
    angles = [r.angle_deg for r in records]
    pairs = pairs_apart(angles, 180.0)
    return {"frames_with_markers": sum(bool(c) for c in found), "min_markers": min_markers,
            "turntable": corner_agreement(found, pairs),
            "registered": corner_agreement(moved_by_registration(found, angles, scans, registered), pairs)}


def moved_by_registration(points: list[dict], angles_deg: list[float], scans: list[RangeScan],
                          registered: list[RangeScan]) -> list[dict]:
    """Points of frames (turntable frame, per frame a dict of arrays), each moved by the pose correction
    registration made to the range scan whose angle is nearest the frame's."""
    scan_angles = np.array([s.angle_deg for s in scans], float)
    corrections = [r.turntable_from_camera @ frames.invert(s.turntable_from_camera) for s, r in zip(scans, registered)]
    moved = []
    for angle, seen in zip(angles_deg, points):
        nearest = int(np.argmin(np.abs((scan_angles - angle + 180.0) % 360.0 - 180.0)))
        moved.append({i: frames.apply(corrections[nearest], c) for i, c in seen.items()})
    return moved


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
    markers = marker_agreement(Session(work), scans, registered) if (Path(work) / MANIFEST).exists() else None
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
        "markers_half_turn": markers,
        "mesh": stats,
        "unsupported": {"tolerance_mm": tolerance_m * 1000, "area_cm2": round(area * 1e4, 3),
                        "share": round(share, 4), "on_platform_cm2": round(bottom * 1e4, 3),
                        "elsewhere_cm2": round((area - bottom) * 1e4, 3)},
    }
