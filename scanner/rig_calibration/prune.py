"""Removing a finished calibration session's frames to save disk (``--keep-frames``).

Once ``rig_calibration.json`` is written, a calibration session is reused as it
is (:func:`scanner.rig_calibration.session.run_calibration_session`), so its
frames are needed only to re-estimate. ``keep="decoded"`` removes the
Gray-code frames of the hand-held poses, most of the session's size, and keeps
every view's white frame (the camera's own view of the board: enough to
re-estimate the camera alone, 'scanner calibrate camera'), the response ramp
and the laser frames; ``keep="none"`` removes every frame. What was removed is
recorded in each folder (:mod:`scanner.io.removed_frames`).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from calibration.errors import ScannerError
from scanner.io.removed_frames import KEEP_FRAMES, remove_frames
from scanner.rig_calibration.view_capture import ViewRecord

log = logging.getLogger(__name__)


def prune_calibration_frames(folder: Path, keep: str) -> int:
    """Remove the frames ``keep`` does not keep from calibration session ``folder``; returns the bytes freed."""
    if keep not in KEEP_FRAMES:
        raise ScannerError(f"--keep-frames must be one of {', '.join(KEEP_FRAMES)}, got {keep!r}")
    folder = Path(folder)
    if keep == "all":
        return 0
    if not (folder / "rig_calibration.json").exists():
        raise ScannerError(f"{folder} has no finished calibration; estimate it before removing its frames")
    reason = f"--keep-frames {keep}, after the calibration was estimated"
    freed = 0
    for view in sorted(folder.glob("*/frames/view_*/view.json")):
        record = ViewRecord.load(view)
        drop = [f.file for f in record.frames if keep == "none" or f.pattern != "white"]
        freed += remove_frames(view.parent, drop, reason=reason)
    if keep == "none":
        response = folder / "response" / "response.json"
        if response.exists():
            meta = json.loads(response.read_text())
            freed += remove_frames(response.parent, meta.get("level_files", []) + meta.get("exposure_files", []),
                                   reason=reason)
        laser = folder / "laser"
        if laser.is_dir():
            freed += remove_frames(laser, [p.name for p in laser.glob("*.png")], reason=reason)
    log.info("removed %.1f MB of calibration frames from %s (--keep-frames %s)", freed / 1e6, folder, keep)
    return freed
