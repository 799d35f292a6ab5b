"""The demo's calibration: a simulated calibration session, as a user would run one on a real rig.

Camera, projector, projector response and turntable axis come from
:func:`scanner.rig_calibration.session.run_calibration_session`; with
``lasers=True`` the laser planes too, from the board crossed by each laser
(:mod:`scanner.rig_calibration.laser_session`); with ``stereo=True`` the second camera
and its pose, from the board held in front of both cameras
(:mod:`scanner.rig_calibration.stereo_session`). Cameras narrower than
:data:`MIN_CALIBRATION_WIDTH` are calibrated at that width (a second simulated
rig of the same design) and the camera model is scaled, as one would
calibrate a real camera at full resolution and scale it for a binned mode.
Finished parts in the folder are reused.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from calibration.stereo import StereoOptions
from drivers.rig import Rig
from scanner.rig_calibration.laser_session import (
    calibrate_laser_folder,
    capture_laser_calibration,
    with_laser_planes,
)
from scanner.rig_calibration.session import CalibrationSessionOptions, run_calibration_session
from scanner.rig_calibration.stereo_session import (
    calibrate_stereo_folder,
    capture_stereo_calibration,
    with_stereo,
)

#: Narrowest camera the calibration session is run at (board corners need ~20 px squares).
MIN_CALIBRATION_WIDTH = 480


def _calibrate(folder: Path, rig: Rig, lasers: bool, stereo: bool,
               options: CalibrationSessionOptions | None) -> RigCalibration:
    options = options or CalibrationSessionOptions()
    calibration = run_calibration_session(folder, rig, options=options)
    if stereo:
        capture_stereo_calibration(folder / "stereo", rig, board=options.board, poses=options.hand_poses)
        calibration = with_stereo(calibration, *calibrate_stereo_folder(
            folder / "stereo", board=options.board, options=StereoOptions(left_camera=calibration.camera)))
    if lasers:
        laser_folder = folder / "laser"
        if not (laser_folder / "laser_calibration.json").exists():
            capture_laser_calibration(laser_folder, rig)
        calibration = with_laser_planes(calibration, calibrate_laser_folder(laser_folder, calibration.camera))
    return calibration


def calibrate_sim_rig(folder: Path, rig: Rig, *, lasers: bool, reopen: Callable[[int], Rig],
                      stereo: bool = False, options: CalibrationSessionOptions | None = None) -> RigCalibration:
    """The rig's calibration estimated from a calibration session in ``folder`` (``rig`` open).

    ``reopen(width)`` gives the same simulated rig with a camera ``width`` pixels wide; ``options``
    (default: :class:`CalibrationSessionOptions` ()) what the session captures.
    """
    width = rig.camera.resolution[0]
    if width >= MIN_CALIBRATION_WIDTH:
        return _calibrate(Path(folder), rig, lasers, stereo, options)
    cal_rig = reopen(MIN_CALIBRATION_WIDTH)
    with cal_rig:
        calibration = _calibrate(Path(folder), cal_rig, lasers, stereo, options)
    factor = width / calibration.camera.width
    calibration.camera = calibration.camera.scaled(factor)
    if calibration.stereo is not None:
        calibration.stereo = dataclasses.replace(calibration.stereo, right=calibration.stereo.right.scaled(factor),
                                                 F=None)
    if calibration.camera.shape != rig.camera.resolution[::-1]:
        raise ScannerError(f"a {width}-pixel camera is not a scaled {MIN_CALIBRATION_WIDTH}-pixel one; "
                           f"run the demo with --camera-width {MIN_CALIBRATION_WIDTH} or more")
    return calibration
