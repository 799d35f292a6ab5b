"""The demo's calibration: a simulated calibration session, as a user would run one on a real rig.

As a user does: the board is printed and its squares measured (a printer is not exact; the
measured size is what ``--board`` is given), the projector's latency is measured
(:func:`scanner.rig_calibration.projector_latency.measure_latency`, kept in
``projector_latency.json`` so a re-run does not measure again), then camera, projector,
projector response and turntable axis come from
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
import json
import logging
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path

from calibration.atomic_io import write_text_atomic
from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from calibration.stereo import StereoOptions
from drivers.rig import Rig
from scanner.rig_calibration.laser_session import (
    LaserCalibrationOptions,
    calibrate_laser_folder,
    capture_laser_calibration,
    with_laser_planes,
)
from scanner.rig_calibration.projector_latency import LatencyResult, measure_latency
from scanner.rig_calibration.session import CalibrationSessionOptions, run_calibration_session
from scanner.rig_calibration.stereo_session import (
    calibrate_stereo_folder,
    capture_stereo_calibration,
    with_stereo,
)

log = logging.getLogger(__name__)

#: Narrowest camera the calibration session is run at (board corners need ~20 px squares).
MIN_CALIBRATION_WIDTH = 480


def _board_as_measured(rig: Rig, options: CalibrationSessionOptions) -> CalibrationSessionOptions:
    """The user prints the board of ``options`` and passes the square size they measure on the print."""
    operator = rig.operator
    if not (hasattr(operator, "print_board") and hasattr(operator, "measured_board")):
        return options
    operator.print_board(options.board)
    measured = operator.measured_board()
    log.info("board printed from %s; its squares measure %s", options.board, measured)
    return replace(options, board=measured)


def measure_projector_latency(folder: Path, rig: Rig) -> LatencyResult | None:
    """The projector's latency (measured once; the result is kept in the folder)."""
    if rig.projector is None:
        return None
    path = folder / "projector_latency.json"
    if path.exists():
        d = json.loads(path.read_text())
        result = LatencyResult(int(d["frames"]), tuple(d["per_change_frames"]), float(d["contrast"]),
                               float(d["lit_fraction"]), d.get("frame_period_s"))
    else:
        result = measure_latency(rig.camera, rig.projector)
        folder.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps(asdict(result), indent=1))
    log.info("projector latency: %d camera frame(s)", result.frames)
    if rig.calibration is not None:
        result.store_in(rig.calibration)       # the capture discards that many frames per pattern
    return result


def _calibrate(folder: Path, rig: Rig, lasers: bool, stereo: bool,
               options: CalibrationSessionOptions | None) -> RigCalibration:
    options = _board_as_measured(rig, options or CalibrationSessionOptions())
    latency = measure_projector_latency(folder, rig)
    calibration = run_calibration_session(folder, rig, options=options)
    if latency is not None:
        latency.store_in(calibration)
    if stereo:
        capture_stereo_calibration(folder / "stereo", rig, board=options.board, poses=options.hand_poses)
        calibration = with_stereo(calibration, *calibrate_stereo_folder(
            folder / "stereo", board=options.board, options=StereoOptions(left_camera=calibration.camera)))
    if lasers:
        # The same printed board, with the square as measured (the nominal one would scale every
        # board pose, and the planes with them: 1.5 mm off at 0.3% on the realistic rig).
        laser_options = LaserCalibrationOptions(board=options.board)
        laser_folder = folder / "laser"
        if not (laser_folder / "laser_calibration.json").exists():
            capture_laser_calibration(laser_folder, rig, options=laser_options)
        calibration = with_laser_planes(calibration, calibrate_laser_folder(laser_folder, calibration.camera,
                                                                            options=laser_options))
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
