"""Removing a reconstructed session's frames to save disk, keeping what resumes and reprocesses it.

A session's frames are most of its size (a 16-view Gray-code scan at 1280x1024
stores 42 frames a station). Once its range scans (``scans/``) are written, it
can be reprocessed from them (``scanner reconstruct S --from-stage poses``:
registration, fusion and meshing with any options), so ``keep="decoded"``
removes every frame but those that colour the scans (``FrameSpec.colour``, the
white and black frames) and ``keep="none"`` removes them all. Every station
stays complete (:mod:`scanner.io.removed_frames` records what was removed), so
a resumed scan captures nothing again. Decoding again (other decoder options,
another calibration) needs the frames: keep them with ``keep="all"``.
"""

from __future__ import annotations

import logging

from calibration.errors import ScannerError
from scanner.io.removed_frames import KEEP_FRAMES, remove_frames
from scanner.sessions.folder import Session

log = logging.getLogger(__name__)


def prune_session_frames(session: Session, keep: str) -> int:
    """Remove the frames ``keep`` does not keep from every captured station; returns the bytes freed."""
    if keep not in KEEP_FRAMES:
        raise ScannerError(f"--keep-frames must be one of {', '.join(KEEP_FRAMES)}, got {keep!r}")
    if keep == "all":
        return 0
    if not (session.path / "scans" / "index.json").exists():
        raise ScannerError(f"{session.path} has no range scans yet; reconstruct it before removing its frames")
    freed = 0
    for station in session.stations:
        record = session.completed_record(station.index, verify=False)
        if record is None:
            continue
        colour = {f.name for f in station.frames if f.colour}
        drop = [f.file for f in record.frames if keep == "none" or f.name not in colour]
        freed += remove_frames(session.station_dir(station.index), drop,
                               reason=f"--keep-frames {keep}, after the range scans were made")
    log.info("removed %.1f MB of frames from %s (--keep-frames %s)", freed / 1e6, session.path, keep)
    return freed
