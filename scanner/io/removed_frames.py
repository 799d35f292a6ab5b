"""Frames removed on purpose from a finished capture, recorded so that nothing takes them for lost.

A station (or calibration view) folder whose frames were deleted after they
were used (``scanner demo --keep-frames decoded|none``) holds a
``frames_removed.json`` naming the files and why. Checks of a folder's
integrity skip those files, so a resumed run does not capture the station
again, and reading one gives an error that says what happened instead of
"missing or damaged".
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

from calibration.atomic_io import write_text_atomic

MARKER = "frames_removed.json"

#: What a finished run keeps of its frames: ``all``; ``decoded``: only those that colour the range scans
#: (and, of a calibration session, each view's white frame); ``none``.
KEEP_FRAMES = ("all", "decoded", "none")


def removed_frames(folder: Path) -> set[str]:
    """File names removed on purpose from ``folder`` (empty if none)."""
    path = Path(folder) / MARKER
    try:
        return set(json.loads(path.read_text())["files"])
    except (FileNotFoundError, ValueError, KeyError, TypeError):
        return set()


def remove_frames(folder: Path, files: Iterable[str], *, reason: str) -> int:
    """Delete ``files`` of ``folder``, recording them (the record first, so a crash loses nothing). Bytes freed."""
    folder = Path(folder)
    files = sorted(set(files))
    if not files:
        return 0
    done = removed_frames(folder)
    write_text_atomic(folder / MARKER, json.dumps({"files": sorted(done | set(files)), "reason": reason}, indent=1))
    freed = 0
    for name in files:
        path = folder / name
        try:
            freed += path.stat().st_size
            path.unlink()
        except FileNotFoundError:
            pass
    return freed


def removed_message(path: Path) -> str | None:
    """Why frame ``path`` is absent, if it was removed on purpose (else None)."""
    if Path(path).name not in removed_frames(Path(path).parent):
        return None
    reason = json.loads((Path(path).parent / MARKER).read_text()).get("reason", "")
    return f"frame {path} was removed after it was used ({reason})"
