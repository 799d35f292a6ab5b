"""The stereo pair's part of a calibration session: the board held in front of both cameras.

For each hand-held pose the operator places the board and both cameras take a frame under
the projector's full white (the room's light without a projector); frames are written first
(``stereo/left_NNN.png``, ``stereo/right_NNN.png``, ``stereo/pose_NNN.json`` last per pose), so an
interrupted capture resumes. :func:`calibration.stereo.calibrate_stereo` then gives the second
camera and its pose; the rig calibration keeps its own (left) camera and gains
``stereo``. Nothing here reads the projector's calibration.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np

from calibration.atomic_io import write_text_atomic
from calibration.boards import parse_board
from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from calibration.stereo import StereoOptions, calibrate_stereo, rectify
from drivers.rig import Rig
from scanner.io.images import to_grey, write_png
from scanner.rig_calibration.from_frames import read_image
from scanner.rig_calibration.projector_latency import settle_frames

log = logging.getLogger(__name__)


def capture_stereo_calibration(folder: Path, rig: Rig, *, board: str, poses: int) -> None:
    """Capture the board at ``poses`` hand-held poses with the main and the ``right`` camera (resumable)."""
    folder = Path(folder)
    if "right" not in rig.cameras:
        raise ScannerError("the rig has no second camera 'right'; add a [right_camera] section to the rig file")
    operator = rig.operator
    if operator is None:
        raise ScannerError("nobody to place the calibration board: this rig has no operator")
    operator.use_board(board)
    right = rig.cameras["right"]
    settle = settle_frames(rig.calibration)
    if rig.projector is not None:
        w, h = rig.projector.resolution
        rig.projector.show(np.full((h, w), 255, np.uint8))
    try:
        for i in range(poses):
            if (folder / f"pose_{i:03d}.json").exists():
                continue
            operator.place_board(i)
            for cam in (rig.camera, right):
                for _ in range(settle):
                    cam.capture()
            names = {}
            for side, cam in (("left", rig.camera), ("right", right)):
                names[side] = f"{side}_{i:03d}.png"
                write_png(folder / names[side], to_grey(cam.capture().image))
            write_text_atomic(folder / f"pose_{i:03d}.json", json.dumps({"index": i, **names}))
    finally:
        if rig.projector is not None:
            rig.projector.blank()
    if hasattr(operator, "remove_board"):
        operator.remove_board()


def calibrate_stereo_folder(folder: Path, *, board: str, options: StereoOptions | None = None):
    """The stereo calibration of a captured folder: a :class:`calibration.stereo.StereoResult` and its
    rectification (for the vertical disparity left on the corners). Give ``options.left_camera`` (the rig
    calibration's camera) so that the pair's pose is consistent with the camera the rig uses."""
    folder = Path(folder)
    records = sorted(folder.glob("pose_*.json"))
    if not records:
        raise ScannerError(f"no stereo calibration frames in {folder}; capture them first")
    left, right = [], []
    for p in records:
        r = json.loads(p.read_text())
        left.append((r["left"], read_image(folder / r["left"])))
        right.append((r["left"], read_image(folder / r["right"])))     # paired by name
    result = calibrate_stereo(left, right, parse_board(board), options=options or StereoOptions())
    return result, rectify(result)


def with_stereo(calibration: RigCalibration, result, rectification) -> RigCalibration:
    """``calibration`` with the stereo pair of ``result`` and its quality figures."""
    out = dataclasses.replace(calibration, stereo=result.stereo_pair(), quality=dict(calibration.quality))
    out.quality["stereo"] = result.quality(rectification)
    log.info("stereo pair: rms %.3f px, baseline %.4f m, rectified vertical disparity %.3f px rms",
             result.rms_px, float(np.linalg.norm(result.T)), rectification.vertical_disparity_rms_px or 0.0)
    return out
