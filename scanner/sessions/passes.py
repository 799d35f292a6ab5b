"""Further passes of a turntable scan: the object laid in another position, captured as a session of its own.

``scanner scan --resume SESSION --new-pass`` adds pass ``SESSION/pass_K`` (K = 2, 3, ...): a complete
session (manifest, frames, checksums; resumable like any other) with the parent's rig file and
calibration, captured after the user has laid the object down in a new position. Reconstruction
of the parent then registers every pass to the first and fuses them all without a platform
closure (:func:`reconstruct_passes`), so the model includes the underside.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

from calibration.atomic_io import write_text_atomic
from calibration.errors import ScannerError
from drivers.rig import Rig
from scanner import __version__
from scanner.io.ply import write_ply
from scanner.merge.passes import register_passes
from scanner.merge.register_and_fuse import fuse
from scanner.sessions.folder import Session
from scanner.sessions.reconstruct import default_options, reconstruct_session
from scanner.sessions.rig_file import build_rig, load_rig_file
from scanner.sessions.start import ScanOutcome, start_scan

log = logging.getLogger(__name__)


def pass_folders(session: Session | Path) -> list[Path]:
    """The further passes of a session (``pass_2``, ``pass_3``, ... holding a session), in order."""
    root = session.path if isinstance(session, Session) else Path(session)
    found = [p for p in root.glob("pass_*") if (p / "session.json").exists() and p.name[5:].isdigit()]
    return sorted(found, key=lambda p: int(p.name[5:]))


def next_pass_folder(session: Session) -> Path:
    """Where the next pass goes: after the last one, or the last one if it is not complete yet."""
    existing = pass_folders(session)
    if existing and len(Session(existing[-1]).completed_indices(verify=False)) < len(Session(existing[-1]).stations):
        return existing[-1]
    return session.path / f"pass_{len(existing) + 2}"


def add_pass(session_path: str | Path, *, progress: bool = True, rig: Rig | None = None) -> ScanOutcome:
    """Capture (or continue) the next pass of ``session_path`` with its rig file and calibration."""
    parent = Session(session_path)
    folder = next_pass_folder(parent)
    if (folder / "session.json").exists():
        from scanner.sessions.start import resume_scan

        return resume_scan(folder, progress=progress, rig=rig)
    folder.mkdir(parents=True, exist_ok=True)
    rig_path = folder / "rig.toml"
    text = [ln for ln in parent.manifest.rig_text.splitlines() if not ln.strip().startswith("calibration")]
    write_text_atomic(rig_path, 'calibration = "../calibration.json"\n' + "\n".join(text) + "\n")
    views = len(parent.manifest.plan.angles_deg)
    if rig is None:
        rig = build_rig(load_rig_file(rig_path))
        place = getattr(rig.operator, "place_object", None)
        if place is not None:       # a simulated rig: its operator lays the object down for this pass
            place(int(folder.name[5:]) - 1)
    return start_scan(rig_path, folder, method=parent.manifest.method, views=views, progress=progress, rig=rig)


def reconstruct_passes(session: Session | str | Path, *, first=None, progress: bool = True) -> dict:
    """Register every pass to the first and fuse them (no platform closure); writes ``mesh_passes.ply``.

    Every pass is reconstructed (``first``: the session's own reconstruction, if already done).
    Returns the record also written to ``passes.json``.
    """
    if not isinstance(session, Session):
        session = Session(session)
    folders = pass_folders(session)
    if not folders:
        raise ScannerError(f"{session.path} has no further passes (pass_2/, ...); add one with "
                           f"'scanner scan --resume {session.path} --new-pass'")
    results = [first if first is not None else reconstruct_session(session, progress=progress)]
    for folder in folders:
        results.append(reconstruct_session(Session(folder), progress=progress))
    kept, alignments = register_passes([r.scans for r in results])
    options = dataclasses.replace(default_options(session), close_on_platform=False, registration=None)
    mesh = fuse([s for p in kept for s in p], options, progress=progress)
    out = session.path / "mesh_passes.ply"
    write_ply(out, mesh.vertices, mesh.triangles, mesh.normals,
              comments=[f"scanner {__version__}", f"{len(kept)} passes of session {session.path.name}"])
    record = {"passes": 1 + len(folders), "merged": len(kept), "alignments": [a.to_dict() for a in alignments],
              "mesh": str(out), "mesh_stats": mesh.stats.to_dict(), "platform_closure": False}
    write_text_atomic(session.path / "passes.json", json.dumps(record, indent=1))
    return record
