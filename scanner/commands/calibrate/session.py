"""``scanner calibrate session --rig RIG.toml``: capture and estimate a whole rig's calibration.

Drives the rig's devices: measures the projector's latency, then runs a
calibration session (:mod:`scanner.rig_calibration.session`: board poses under
Gray-code patterns, a grey-level ramp, the board on the turntable; a rig
without a projector, such as a Ciclop, gets camera and turntable axis from
board poses under room light), prompting
the person at the terminal to place the board (a simulated rig's own operator
places it there), and optionally the laser planes. Every frame is on disk in
``--folder`` first; running the command again resumes the session.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from calibration.errors import ScannerError
from scanner.commands.args import int_at_least

NAME = "session"

#: What ``--help`` says (plain text: argparse shows it as it is).
DESCRIPTION = ("Drive the rig's devices: measure the projector's latency, then run a calibration session "
               "(board poses under Gray-code patterns, a grey-level ramp, the board standing and lying on the "
               "turntable; a rig without a projector, such as a Ciclop, gets its camera and turntable axis from "
               "board poses under room light), prompting you to place the board (a simulated rig's own "
               "operator places it), and optionally the laser planes. Every frame is on disk in --folder "
               "first; running the command again resumes the session.")


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("session", help="capture and calibrate camera, projector, latency, turntable axis and lasers of a rig",
                       description=DESCRIPTION)
    p.add_argument("--rig", required=True, type=Path, help="rig file (TOML) naming the devices")
    p.add_argument("--out", required=True, type=Path, help="rig calibration file to write (JSON)")
    p.add_argument("--folder", type=Path, default=None,
                   help="where the calibration frames go (default: OUT without .json, plus '-frames')")
    p.add_argument("--board", default="checkerboard:9x7:0.025",
                   help="the board's spec (default checkerboard:9x7:0.025; print it with 'scanner board')")
    p.add_argument("--poses", type=int_at_least(6), default=14, help="hand-held board poses (default 14)")
    p.add_argument("--lasers", action="store_true", help="also calibrate the rig's laser planes")
    p.add_argument("--no-latency", action="store_true", help="do not measure the projector's latency")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from calibration.camera_model import CameraModel
    from calibration.rig_calibration import RigCalibration
    from scanner.progress.terminal import bar_safe_input, shown
    from scanner.rig_calibration.laser_session import (
        calibrate_laser_folder,
        capture_laser_calibration,
        with_laser_planes,
    )
    from scanner.rig_calibration.projector_latency import measure_latency
    from scanner.rig_calibration.session import (
        CalibrationSessionOptions,
        TerminalOperator,
        run_calibration_session,
    )
    from scanner.sessions.rig_file import build_rig, load_rig_file

    if args.out.exists() and args.out.is_dir():
        raise ScannerError(f"--out {args.out} is a folder; give the calibration file's name, e.g. rig.json")
    folder = args.folder or args.out.with_name(args.out.stem + "-frames")
    rig_file = load_rig_file(args.rig)
    rig = build_rig(dataclasses.replace(rig_file, calibration=None))   # what is being calibrated
    with rig, shown(not args.no_progress):
        if rig.turntable is None:
            raise ScannerError(f"{args.rig} has no [turntable]: a calibration session needs one (calibrate a "
                               f"camera alone with 'scanner calibrate camera IMAGES...')")
        operator = getattr(rig, "operator", None) or TerminalOperator(prompt=bar_safe_input)
        if rig.calibration is None:       # a stand-in until the camera is calibrated: holds the latency only
            w, h = rig.camera.resolution
            rig.calibration = RigCalibration(CameraModel.from_fov(w, h, hfov_deg=60.0), source="placeholder")
        latency = None
        if not args.no_latency and rig.projector is not None:
            print("measuring the projector's latency: the camera must see a surface the projector lights")
            latency = measure_latency(rig.camera, rig.projector)
            latency.store_in(rig.calibration)
            print(f"projector latency: {latency.frames} camera frame(s)")
        options = CalibrationSessionOptions(board=args.board, hand_poses=args.poses)
        calibration = run_calibration_session(folder, rig, operator=operator, options=options)
        if latency is not None:
            latency.store_in(calibration)
        if args.lasers:
            if rig.laser is None:
                raise ScannerError(f"--lasers: {args.rig} has no [laser] section")
            laser_folder = folder / "laser"
            if not (laser_folder / "laser_calibration.json").exists():
                capture_laser_calibration(laser_folder, rig, operator=operator)
            calibration = with_laser_planes(calibration, calibrate_laser_folder(laser_folder, calibration.camera))
    calibration.save(args.out)
    cam, proj = calibration.camera, calibration.projector
    print(f"camera fx {cam.K[0, 0]:.2f} fy {cam.K[1, 1]:.2f} cx {cam.K[0, 2]:.2f} cy {cam.K[1, 2]:.2f} "
          f"(RMS {cam.rms_px:.3f} px)" + ("" if proj is None else
                                          f"; projector fx {proj.K[0, 0]:.2f} (RMS {proj.rms_px:.3f} px)"))
    axis = calibration.camera_from_base[:3, 2]
    print(f"turntable axis in the camera frame {np.round(axis, 4).tolist()}; "
          f"{len(calibration.laser_planes)} laser plane(s)")
    print(f"calibration: {args.out}  (frames in {folder}; set calibration = \"{args.out.name}\" in the rig file)")
    return 0
