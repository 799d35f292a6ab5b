"""What the viewer shows: a mesh file, a scan session or a demo folder, described for the page.

:func:`target_for` decides what a path is; :func:`describe` gives the page's JSON: the meshes (with
the units their files record), and for a session each station (its reported angle, its first frame,
its range scan's depth, its registered pose), for a demo the report, its figures, its sessions and
the ground truth the error map is measured against. Folders are read leniently (``.get`` with
defaults, nothing verified): the viewer shows what is there, also a session still being captured.
"""

from __future__ import annotations

import json
import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration.errors import ScannerError
from scanner.geometry.turntable_pose import turntable_from_camera

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".ply", ".stl", ".obj", ".glb")
TRUTH_IN_DEMO = "object_placed.ply"
TRUTH_IN_SESSION = "ground_truth/object_placed.ply"

_UNITS = re.compile(rb"\bunits?\s*[:=]?\s*(millimet(?:re|er)s?|mm|centimet(?:re|er)s?|cm|inch(?:es)?|met(?:re|er)s?|m)\b",
                    re.IGNORECASE)
_UNIT_NAMES = {"mm": "mm", "millim": "mm", "cm": "cm", "centim": "cm", "inch": "in", "m": "m", "met": "m"}


@dataclass(frozen=True)
class Target:
    """What is served: ``kind`` is ``"mesh"``, ``"session"``, ``"demo"`` or ``"folder"`` (a run's output
    folder that is still being written); ``root`` the folder files come from; ``allowed`` the only
    files served from it (a mesh file shown on its own), or None for all."""

    kind: str
    root: Path
    allowed: frozenset[str] | None = None


def _kind_of_folder(folder: Path) -> str:
    if (folder / "session.json").is_file():
        return "session"
    if (folder / "demo.json").is_file() or (folder / "report.json").is_file():
        return "demo"
    return "folder"


def target_for(path: str | Path, *, live: bool = False) -> Target:
    """The target for ``path``: a mesh file, or a session or demo folder (``live``: any folder, even empty)."""
    path = Path(path)
    if path.is_file():
        if path.suffix.lower() not in MESH_SUFFIXES:
            raise ScannerError(f"{path} is not a mesh the viewer reads ({', '.join(MESH_SUFFIXES)}); give a mesh "
                               f"file, a scan session or a demo folder")
        return Target("mesh", path.resolve().parent, frozenset([path.name]))
    if not path.is_dir():
        raise ScannerError(f"{path} does not exist; give a mesh file, a scan session or a demo folder")
    kind = _kind_of_folder(path)
    if kind == "folder" and not live:
        raise ScannerError(f"{path} is neither a scan session (no session.json) nor a demo folder (no demo.json); "
                           f"give one of those, or a mesh file")
    return Target(kind, path.resolve())


def check_viewable(target: Target) -> None:
    """Refuse, before serving, what the page could not show: a damaged mesh file (read in full with
    :func:`scanner.io.mesh.read_mesh`), a session whose manifest or calibration is damaged
    (:class:`scanner.sessions.folder.Session`), or a demo folder whose ``demo.json`` is not a JSON
    object. A :class:`ScannerError` naming the file. (A frame that cannot be shown is left out of
    the page; the viewer shows what there is.)"""
    from scanner.io.mesh import read_mesh

    if target.kind == "mesh":
        read_mesh(target.root / next(iter(target.allowed or ())))
        return
    if target.kind == "session":
        from scanner.sessions.folder import Session
        Session(target.root)            # the manifest and the calibration, checked as reconstruction does
    for name in ("session.json", "demo.json"):
        path = target.root / name
        if path.is_file():
            try:
                value = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as e:
                raise ScannerError(f"{path} is damaged ({e}); the viewer cannot describe the folder") from None
            if not isinstance(value, dict) or (name == "session.json" and not isinstance(value.get("stations"), list)):
                raise ScannerError(f"{path} is damaged (not the object scanner writes); the viewer cannot describe "
                                   f"the folder")


def mesh_units(path: Path) -> str | None:
    """The length unit a mesh file records (``"m"``, ``"mm"``, ``"cm"``, ``"in"``), or None if it says none.

    glTF is metres by its specification; PLY and OBJ say it in a comment, STL in its 80-byte header.
    """
    if path.suffix.lower() == ".glb":
        return "m"
    try:
        with open(path, "rb") as f:
            head = f.read(80 if path.suffix.lower() == ".stl" else 4096)
    except OSError:
        return None
    if path.suffix.lower() == ".ply":
        head = head.split(b"end_header")[0]
    elif path.suffix.lower() == ".obj":
        head = b"\n".join(line for line in head.splitlines() if line.startswith(b"#"))
    m = _UNITS.search(head)
    if m is None:
        return None
    word = m.group(1).decode().lower()
    return next(v for k, v in _UNIT_NAMES.items() if word.startswith(k) and (k != "m" or word == "m"))


def _rel(root: Path, path: Path) -> str:
    return path.relative_to(root).as_posix()


def _mesh(root: Path, path: Path, label: str, role: str) -> dict:
    return {"path": _rel(root, path), "label": label, "role": role, "units": mesh_units(path),
            "bytes": path.stat().st_size}


def _json(path: Path) -> dict:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        log.debug("cannot read %s: %s", path, e)
        return {}
    return value if isinstance(value, dict) else {}


def _poses(folder: Path) -> dict[int, list]:
    """Registered ``turntable_from_camera`` per station, from ``poses.json`` and the scans' labels."""
    labels = _json(folder / "scans" / "index.json").get("scans", [])
    poses = _json(folder / "poses.json").get("poses", [])
    out = {}
    for label, pose in zip(labels, poses):
        m = re.fullmatch(r"station_(\d+)", str(label))
        if m:
            out[int(m.group(1))] = pose
    return out


def describe_session(root: Path, folder: Path) -> dict:
    """A session folder under ``root``, for the page (paths relative to ``root``)."""
    manifest = _json(folder / "session.json")
    poses = _poses(folder)
    stations = []
    for st in manifest.get("stations", []):
        index = int(st.get("index", len(stations)))
        station_dir = folder / "frames" / f"station_{index:03d}"
        record = _json(station_dir / "station.json")
        frames = record.get("frames") or []
        scan = folder / "scans" / f"station_{index:03d}.npz"
        stations.append({
            "index": index,
            "target_deg": st.get("angle_deg"),
            "angle_deg": record.get("angle_deg", st.get("angle_deg")),
            "captured": bool(record),
            "frame": _rel(root, station_dir / frames[0]["file"]) if frames else None,
            "depth": _rel(root, scan) if scan.is_file() else None,
            "pose": poses.get(index),
            "events": record.get("events", []),
        })
    calibration = _json(folder / "calibration.json")
    base = calibration.get("camera_from_base")
    for st in stations:         # where the camera stood, in the object's (turntable) frame
        if st["pose"] is not None:
            st["pose_source"] = "registration"
        elif base is not None and st["angle_deg"] is not None:
            st["pose"] = turntable_from_camera(np.asarray(base, float), float(st["angle_deg"])).tolist()
            st["pose_source"] = "turntable angle"
    meshes = [_mesh(root, p, label, role) for p, label, role in
              ((folder / "mesh.ply", f"reconstruction ({manifest.get('method', '?')})", "reconstruction"),
               (folder / "true_calibration" / "mesh.ply", "the same frames with the true calibration", "twin"))
              if p.is_file()]
    truth = folder / TRUTH_IN_SESSION
    return {
        "kind": "session", "name": folder.name, "path": "" if folder == root else _rel(root, folder),
        "method": manifest.get("method"), "created": manifest.get("created"),
        "camera_size": manifest.get("camera_size"), "projector_size": manifest.get("projector_size"),
        "working_radius_m": manifest.get("working_radius_m"), "working_height_m": manifest.get("working_height_m"),
        "stations": stations, "meshes": meshes,
        "previews": [_rel(root, p) for p in sorted((folder / "previews").glob("*.png"))],
        "truth": _rel(root, truth) if truth.is_file() else None,
    }


def describe_demo(root: Path) -> dict:
    """A demo folder: its meshes, report, figures and sessions."""
    settings = _json(root / "demo.json").get("settings", {})
    sessions = [describe_session(root, d) for d in sorted(root.glob("scan_*")) if (d / "session.json").is_file()]
    meshes = [_mesh(root, root / "mesh.ply", "reconstruction", "reconstruction")] if (root / "mesh.ply").is_file() \
        else []
    for s in sessions:
        meshes += [{**m, "label": f"{s['name']}: {m['label']}"} for m in s["meshes"]]
    figures = [{"path": p, "label": f"{s['name']}: {Path(p).stem}"} for s in sessions for p in s["previews"]]
    truth = root / TRUTH_IN_DEMO
    return {"kind": "demo", "name": root.name, "settings": settings,
            "report": "report.json" if (root / "report.json").is_file() else None,
            "meshes": meshes, "figures": figures, "sessions": sessions,
            "truth": TRUTH_IN_DEMO if truth.is_file() else None}


def describe(target: Target) -> dict:
    """The page's description of ``target`` (read afresh: a live run's folder changes)."""
    root = target.root
    if target.kind == "mesh":
        name = next(iter(target.allowed or ()))
        return {"kind": "mesh", "name": name, "meshes": [_mesh(root, root / name, name, "mesh")], "truth": None}
    kind = _kind_of_folder(root) if root.is_dir() else "folder"
    if kind == "session":
        return describe_session(root, root)
    if kind == "demo":
        return describe_demo(root)
    return {"kind": "folder", "name": root.name, "meshes": [], "truth": None}


def truth_for(target: Target, mesh: str) -> Path | None:
    """The ground-truth mesh to compare ``mesh`` (relative to the root) with, if the folder has one."""
    root = target.root
    if target.kind == "mesh":
        return None
    if (root / TRUTH_IN_DEMO).is_file():
        return root / TRUTH_IN_DEMO
    for parent in Path(mesh).parents:
        candidate = root / parent / TRUTH_IN_SESSION
        if candidate.is_file():
            return candidate
    return None
